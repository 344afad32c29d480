//! Why a load test stopped: a setting refused, an input it cannot use, a step of a run
//! that failed (named, with its cause), or something that did not happen in time.

/// Any error a step of a run passes on (the service builder's, a socket's, a client's).
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why a load test stopped.
#[derive(Debug, thiserror::Error)]
pub enum LoadtestError {
    /// A setting out of its bounds, or settings that contradict each other (the message
    /// names the `cyolo loadtest` flag).
    #[error("{0}")]
    Setting(String),
    /// An input the run cannot use (no frames, a capture with no whole rotation).
    #[error("{0}")]
    Input(String),
    /// A step of a run failed: which step, and why.
    #[error("{step}")]
    Step {
        /// The step (`bare inference`, `HTTP client`, `sensor task`, ...).
        step: String,
        /// Its cause.
        #[source]
        source: BoxError,
    },
    /// Something the run waits for did not happen in time (the warm-up, the sensors'
    /// ports).
    #[error("{0}")]
    Stalled(String),
    /// A failure passed on as it is: building the service, a socket, a decoder.
    #[error(transparent)]
    Other(BoxError),
}

impl LoadtestError {
    /// `source` as the cause of the failed `step`.
    pub(super) fn step(step: impl Into<String>, source: impl Into<BoxError>) -> LoadtestError {
        LoadtestError::Step {
            step: step.into(),
            source: source.into(),
        }
    }

    /// `source` passed on as it is.
    pub(super) fn other(source: impl Into<BoxError>) -> LoadtestError {
        LoadtestError::Other(source.into())
    }
}

impl From<std::io::Error> for LoadtestError {
    fn from(e: std::io::Error) -> Self {
        LoadtestError::other(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    #[test]
    fn a_failed_step_names_itself_and_keeps_its_cause() {
        let e = LoadtestError::step("bare inference", std::io::Error::other("queue closed"));
        assert_eq!(e.to_string(), "bare inference");
        assert_eq!(e.source().unwrap().to_string(), "queue closed");
        // Passed on as it is: the cause's own message and chain.
        let e = LoadtestError::other(LoadtestError::step("outer", std::io::Error::other("inner")));
        assert_eq!(e.to_string(), "outer");
        assert_eq!(e.source().unwrap().to_string(), "inner");
    }
}
