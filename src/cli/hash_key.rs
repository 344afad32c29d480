//! `cyolo hash-key`: reads an API key from stdin and prints its SHA-256 hex digest, the
//! `sha256` of a `cyolo serve --api-key-file` entry, so that operators never store keys in
//! clear. One trailing newline is dropped (`echo KEY | cyolo hash-key` works).

use anyhow::Context;
use complex_yolo::auth;
use std::io::Read;

/// Arguments of `cyolo hash-key` (none: the key comes on stdin, never on the command line,
/// where `ps` and shell history would see it).
#[derive(clap::Args, Debug)]
pub struct Args {}

/// The key of stdin's text: without one trailing `\n` or `\r\n`.
fn key_of(input: &str) -> &str {
    let s = input.strip_suffix('\n').unwrap_or(input);
    s.strip_suffix('\r').unwrap_or(s)
}

/// Runs `cyolo hash-key`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    let mut input = String::new();
    std::io::stdin()
        .read_to_string(&mut input)
        .context("cannot read the key from stdin")?;
    let key = key_of(&input);
    auth::check_key_text(key).map_err(anyhow::Error::msg)?;
    if key.len() < auth::MIN_RECOMMENDED_KEY_LEN {
        eprintln!(
            "warning: a {}-character key is easy to guess; use at least {} (e.g. `openssl rand -hex 32`)",
            key.len(),
            auth::MIN_RECOMMENDED_KEY_LEN
        );
    }
    outln!("{}", auth::hash_key(key))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_trailing_newline_is_dropped() {
        assert_eq!(key_of("abc\n"), "abc");
        assert_eq!(key_of("abc\r\n"), "abc");
        assert_eq!(key_of("abc"), "abc");
        assert_eq!(key_of("abc\n\n"), "abc\n");
    }
}
