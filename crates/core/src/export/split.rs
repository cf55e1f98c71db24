//! Train/test split. Frames propagated from one key frame look almost alike, so by default a
//! key-frame window (a run of consecutive frames whose nearest source key frame is the same)
//! goes to train or to test as a whole; `per_frame` lifts that rule.
use crate::error::{Error, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitRule {
    /// Every frame to train.
    None,
    /// The K-th, 2K-th, … unit (window or frame) in sequence order to test.
    Every(usize),
    /// A seeded random choice of units holding `fraction` of the frames (rounded, at least one
    /// unit when the fraction is positive).
    Fraction { fraction: f64, seed: u64 },
}

impl Default for SplitRule {
    fn default() -> Self {
        SplitRule::Fraction { fraction: 0.1, seed: 1 }
    }
}

/// What the splitter needs of a frame.
#[derive(Clone, Debug)]
pub struct SplitFrame {
    /// Sequence (project) number.
    pub sequence: usize,
    /// Index in its sequence.
    pub index: usize,
    /// Indices of the key frames the frame's labels came from (empty when unknown).
    pub key_frames: Vec<usize>,
}

/// Unit id per frame: consecutive frames of one sequence with the same nearest key frame share it.
/// Frames without key-frame information form units of their own.
pub fn units(frames: &[SplitFrame], per_frame: bool) -> Vec<usize> {
    let mut out = Vec::with_capacity(frames.len());
    let mut last: Option<(usize, usize)> = None;
    let mut unit = 0usize;
    for (i, f) in frames.iter().enumerate() {
        let key = f.key_frames.iter().copied().min_by_key(|&k| (k.abs_diff(f.index), k));
        let this = match (per_frame, key) {
            (false, Some(k)) => Some((f.sequence, k)),
            _ => None,
        };
        if i > 0 && !(this.is_some() && this == last) {
            unit += 1;
        }
        last = this;
        out.push(unit);
    }
    out
}

/// `true` = test, per frame.
pub fn assign(units: &[usize], rule: SplitRule) -> Result<Vec<bool>> {
    let n_units = units.iter().max().map_or(0, |m| m + 1);
    let test_units: Vec<bool> = match rule {
        SplitRule::None => vec![false; n_units],
        SplitRule::Every(k) => {
            if k == 0 {
                return Err(Error::Invalid("--test-every must be at least 1".into()));
            }
            (0..n_units).map(|u| (u + 1) % k == 0).collect()
        }
        SplitRule::Fraction { fraction, seed } => {
            if !(0.0..=1.0).contains(&fraction) {
                return Err(Error::Invalid(format!("--test-fraction {fraction} is not within 0..1")));
            }
            let mut sizes = vec![0usize; n_units];
            for &u in units {
                sizes[u] += 1;
            }
            let target = (fraction * units.len() as f64).round() as usize;
            let mut order: Vec<usize> = (0..n_units).collect();
            order.shuffle(&mut rand_pcg::Pcg64::seed_from_u64(seed));
            let mut test = vec![false; n_units];
            let mut count = 0;
            for u in order {
                if count >= target && !(fraction > 0.0 && count == 0) {
                    break;
                }
                test[u] = true;
                count += sizes[u];
            }
            test
        }
    };
    let out: Vec<bool> = units.iter().map(|&u| test_units[u]).collect();
    if !out.is_empty() && out.iter().all(|&t| t) && rule != SplitRule::Every(1) {
        return Err(Error::Invalid(format!(
            "the split puts all {} frames into test ({} key-frame window(s)); lower the test share or split per frame",
            out.len(),
            n_units
        )));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seq(keys: &[usize]) -> Vec<SplitFrame> {
        keys.iter().enumerate().map(|(i, &k)| SplitFrame { sequence: 0, index: i, key_frames: vec![k] }).collect()
    }

    #[test]
    fn windows_stay_together() {
        let frames = seq(&[0, 0, 0, 0, 0, 10, 10, 10, 10, 10, 20, 20, 20, 20, 20, 30, 30, 30, 30, 30]);
        let u = units(&frames, false);
        assert_eq!(u, [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2, 3, 3, 3, 3, 3]);
        for rule in [SplitRule::Every(2), SplitRule::Fraction { fraction: 0.3, seed: 5 }] {
            let t = assign(&u, rule).unwrap();
            for w in t.chunks(5) {
                assert!(w.iter().all(|&x| x == w[0]), "{rule:?} split a window: {t:?}");
            }
            assert!(t.iter().any(|&x| x) && t.iter().any(|&x| !x));
        }
        assert_eq!(assign(&u, SplitRule::Every(2)).unwrap()[5..10], [true; 5]);
        assert_eq!(units(&frames, true), (0..20).collect::<Vec<_>>());
    }

    #[test]
    fn fraction_is_seeded_and_sized() {
        let keys: Vec<usize> = (0..100).map(|i| i / 5 * 5).collect();
        let u = units(&seq(&keys), false);
        let a = assign(&u, SplitRule::Fraction { fraction: 0.2, seed: 3 }).unwrap();
        let b = assign(&u, SplitRule::Fraction { fraction: 0.2, seed: 3 }).unwrap();
        let c = assign(&u, SplitRule::Fraction { fraction: 0.2, seed: 4 }).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.iter().filter(|&&t| t).count(), 20);
    }

    #[test]
    fn nearest_key_frame_decides_and_sequences_never_merge() {
        let mut f = vec![
            SplitFrame { sequence: 0, index: 4, key_frames: vec![0, 10] },
            SplitFrame { sequence: 0, index: 6, key_frames: vec![0, 10] },
            SplitFrame { sequence: 1, index: 7, key_frames: vec![10] },
        ];
        assert_eq!(units(&f, false), [0, 1, 2]);
        f[1].index = 5;
        assert_eq!(units(&f, false), [0, 0, 1]);
        assert!(assign(&[0, 0, 0], SplitRule::Fraction { fraction: 0.5, seed: 1 }).is_err());
    }
}
