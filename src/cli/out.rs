//! What the commands print on stdout, written so that a reader who closes the pipe early
//! (`cyolo info MODEL | head -1`) ends the command quietly instead of a panic.
//!
//! `println!` panics when stdout is gone. [`outln!`] and [`out!`] write the same text
//! through a locked stdout and hand a write error back to be passed on with `?`: a closed
//! pipe becomes [`StdoutClosed`], which [`closed_stdout`] finds in `main`, and the command
//! exits 0 with nothing on stderr; any other write error is a plain error (exit 1).
//!
//! Exit 0 rather than dying of SIGPIPE (status 141): Rust ignores SIGPIPE, so that a
//! socket whose peer left answers EPIPE instead of killing the process; resetting it to
//! its default for the whole process would let any closed connection of `serve`,
//! `loadtest` or `replay` kill them. Only stdout's own closing is quiet: a broken pipe
//! to a socket or a child process stays an error.

/// stdout's reader closed it: the command stops writing and ends, exit 0.
#[derive(Debug, thiserror::Error)]
#[error("stdout was closed by its reader")]
pub struct StdoutClosed;

/// A write to stdout that failed, as the command's error: [`StdoutClosed`] for a closed
/// pipe, else the I/O error with what it was writing to.
pub fn stdout_error(e: std::io::Error) -> anyhow::Error {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        anyhow::Error::new(StdoutClosed)
    } else {
        anyhow::Error::new(e).context("cannot write to stdout")
    }
}

/// Whether a command ended because stdout was closed ([`StdoutClosed`] anywhere in its
/// error's chain).
pub fn closed_stdout(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| cause.is::<StdoutClosed>())
}

/// `println!` that returns `anyhow::Result<()>` instead of panicking on a closed stdout.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*).map_err($crate::cli::out::stdout_error)
    }};
}

/// `print!` that returns `anyhow::Result<()>`, and flushes (the line is not finished).
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut stdout = std::io::stdout().lock();
        write!(stdout, $($arg)*)
            .and_then(|()| stdout.flush())
            .map_err($crate::cli::out::stdout_error)
    }};
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_broken_pipe_is_a_closed_stdout() {
        let closed = stdout_error(std::io::ErrorKind::BrokenPipe.into());
        assert!(closed_stdout(&closed));
        assert!(closed_stdout(&closed.context("printing the table")));
        let full = stdout_error(std::io::Error::other("disk full"));
        assert!(!closed_stdout(&full));
        assert!(
            format!("{full:#}").contains("cannot write to stdout"),
            "{full:#}"
        );
        // A broken pipe that is not stdout's (a socket, a child) is no quiet end.
        let socket = anyhow::Error::new(std::io::Error::from(std::io::ErrorKind::BrokenPipe));
        assert!(!closed_stdout(&socket));
    }
}
