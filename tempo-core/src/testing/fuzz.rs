//! Mutated inputs for fuzzing parsers: a valid document with a few random edits, drawn from a seed
//! so a failing case replays.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `valid` with one to eight edits drawn from `seed`: a byte replaced (often by one that matters
/// to JSON or TOML), a byte deleted, a byte inserted, a span duplicated, or the rest cut off.
pub fn mutate(valid: &[u8], seed: u64) -> Vec<u8> {
    const SPECIAL: &[u8] = b"{}[]\",:=.-+0123456789eE\n\\ ntfa#'";
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = valid.to_vec();
    for _ in 0..rng.random_range(1..=8) {
        let at = if out.is_empty() { 0 } else { rng.random_range(0..out.len()) };
        match rng.random_range(0..5) {
            0 if !out.is_empty() => {
                out[at] = if rng.random_bool(0.5) {
                    SPECIAL[rng.random_range(0..SPECIAL.len())]
                } else {
                    rng.random()
                };
            }
            1 if !out.is_empty() => {
                out.remove(at);
            }
            2 => out.insert(at, SPECIAL[rng.random_range(0..SPECIAL.len())]),
            3 if !out.is_empty() => {
                let end = (at + rng.random_range(1..=16)).min(out.len());
                let span = out[at..end].to_vec();
                out.splice(at..at, span);
            }
            _ => out.truncate(at),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_replay_from_their_seed_and_change_the_input() {
        let valid = br#"{"tasks": {"reach": {"delta": 0.8, "s_hat": 0.95, "episodes": 3}}}"#;
        assert_eq!(mutate(valid, 7), mutate(valid, 7));
        let changed = (0..100).filter(|&s| mutate(valid, s) != valid).count();
        assert!(changed >= 95, "{changed} of 100 mutations changed the input");
        assert!(mutate(b"", 3).len() <= 8);
    }
}
