//! Tests whose input lies outside the repository (the shared Velodyne captures, the
//! reference decoder's output, `promtool`) never pass without checking anything: when the
//! input is missing they fail under CI (`CI` set, as CI services and `.ci/run` set it) and
//! otherwise say on stderr that they checked nothing.

/// Whether this is a CI run: `CI` set to anything but empty, `0` or `false`.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !matches!(v.trim(), "" | "0" | "false"))
}

/// Reports input `what` missing (`how`: how to provide it): panics under CI, else notes
/// on stderr that the calling test checks nothing. Call it, then return from the test.
#[track_caller]
pub fn missing(what: &str, how: &str) {
    if in_ci() {
        panic!("{what} is missing, and CI must check it: {how}");
    }
    eprintln!("NOT CHECKED (outside CI): {what} is missing; {how}");
}
