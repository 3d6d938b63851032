//! The accepted ranges of the numbers a run is given, in one place for the command line
//! (`cli::values`), batch manifests and the library's own option checks.

use std::time::Duration;

/// Longest accepted timeout: a year. Beyond it a run is not timed but forgotten, and
/// `Duration::from_secs_f64` would overflow not far above.
pub const MAX_TIMEOUT_S: f64 = 365.0 * 24.0 * 3600.0;
/// Most threads, jobs or workers one run may ask for.
pub const MAX_THREADS: usize = 1024;
/// Highest frame rate a stride can be derived from.
pub const MAX_FPS: f64 = 1000.0;
/// Most loop-closure candidates per image (`--loop-pairs K`): beyond that the pair list is
/// no longer a loop search but an exhaustive matching with extra steps.
pub const MAX_LOOP_PAIRS: usize = 100;

pub fn timeout_from_secs(s: f64) -> Result<Duration, String> {
    if s.is_finite() && s > 0.0 && s <= MAX_TIMEOUT_S {
        Ok(Duration::from_secs_f64(s))
    } else {
        Err(format!("must be a number of seconds above 0 and at most {MAX_TIMEOUT_S} (a year), not {s}"))
    }
}

pub fn check_count(n: usize) -> Result<(), String> {
    if (1..=MAX_THREADS).contains(&n) { Ok(()) } else { Err(format!("must be from 1 to {MAX_THREADS}, not {n}")) }
}

/// `loop_pairs = K`: 0 turns them off (over a profile's), else at most [`MAX_LOOP_PAIRS`].
pub fn check_loop_pairs(k: usize) -> Result<(), String> {
    if k <= MAX_LOOP_PAIRS {
        Ok(())
    } else {
        Err(format!("must be at most {MAX_LOOP_PAIRS} candidates per image (0 = off), not {k}"))
    }
}

pub fn check_fps(f: f64) -> Result<(), String> {
    if f.is_finite() && f > 0.0 && f <= MAX_FPS {
        Ok(())
    } else {
        Err(format!("must be a frame rate above 0 and at most {MAX_FPS}, not {f}"))
    }
}
