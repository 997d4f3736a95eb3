//! Timestamp association, within one tolerance: evo's between the stamps of two trajectories
//! (`posefm eval`, the uncertainty's pairs), and a sequence's frames to the poses of its ground
//! truth (TUM-RGBD, EuRoC, `--gt` TUM files).

use std::path::Path;

use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::io::sequence::Frame;

/// evo's default maximum timestamp difference for association, in seconds.
pub const MAX_DIFF: f64 = 0.01;

/// evo's nearest-timestamp association of two stamp lists: returns the matched indices into
/// `a` and into `b`, in the order of the shorter list (the second list on equal length).
pub fn associate(a: &[f64], b: &[f64], max_diff: f64) -> (Vec<usize>, Vec<usize>) {
    let b_longer = b.len() > a.len();
    let (short, long) = if b_longer { (a, b) } else { (b, a) };
    let (mut is, mut il) = (Vec::new(), Vec::new());
    if long.is_empty() {
        return (is, il);
    }
    let sorted = long.windows(2).all(|w| w[1] - w[0] >= 0.0);
    for (i, &s) in short.iter().enumerate() {
        let best = if sorted {
            nearest_sorted(long, s, max_diff)
        } else {
            // argmin of |long - s|, first on ties.
            let (j, d) = long
                .iter()
                .enumerate()
                .map(|(j, &l)| (j, (l - s).abs()))
                .fold((0, f64::INFINITY), |m, x| if x.1 < m.1 { x } else { m });
            (d <= max_diff).then_some(j)
        };
        if let Some(j) = best {
            is.push(i);
            il.push(j);
        }
    }
    if b_longer {
        (is, il)
    } else {
        (il, is)
    }
}

/// evo's binary-search match in sorted stamps.
fn nearest_sorted(long: &[f64], s: f64, max_diff: f64) -> Option<usize> {
    let (first, last) = (long[0], long[long.len() - 1]);
    if s < first - max_diff || s > last + max_diff {
        return None;
    }
    let mut j = long.partition_point(|&l| l <= s); // searchsorted side = right
    if j >= long.len() {
        j = long.len() - 1;
    }
    let ub = long[j] - s;
    let lb = if j > 0 {
        s - long[j - 1]
    } else {
        f64::INFINITY
    };
    if ub <= max_diff && ub < lb {
        Some(j)
    } else if lb <= max_diff && lb <= ub {
        Some(j - 1)
    } else {
        None
    }
}

/// For each frame the pose with the nearest stamp within [`MAX_DIFF`] (frames without a
/// timestamp use their index in the whole sequence); an error names the first frame not
/// covered.
pub fn associate_frames(
    frames: &[Frame],
    stamps: &[f64],
    poses: &[Pose],
    source: &Path,
) -> Result<Vec<Pose>> {
    let mut order: Vec<usize> = (0..stamps.len()).collect();
    order.sort_by(|&a, &b| stamps[a].total_cmp(&stamps[b]));
    let sorted: Vec<f64> = order.iter().map(|&i| stamps[i]).collect();
    let mut out = Vec::with_capacity(frames.len());
    for f in frames {
        let i = f.index;
        let t = f.timestamp.unwrap_or(i as f64);
        let j = sorted.partition_point(|&s| s < t);
        let best = [j.checked_sub(1), (j < sorted.len()).then_some(j)]
            .into_iter()
            .flatten()
            .min_by(|&a, &b| (sorted[a] - t).abs().total_cmp(&(sorted[b] - t).abs()));
        let Some(best) = best else {
            return Err(Error::Invalid(format!("{}: no poses", source.display())));
        };
        let d = (sorted[best] - t).abs();
        if d > MAX_DIFF {
            return Err(Error::Invalid(format!(
                "{}: the ground truth does not cover frame {i} ({}, t = {t} s): its nearest pose is {d:.3} s away (at most {MAX_DIFF} s); choose covered frames with --frames START:END or leave the ground truth out with --no-gt",
                source.display(),
                f.path.display()
            )));
        }
        out.push(poses[order[best]]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn association_matches_evo_rules() {
        let a = [0.0, 1.0, 2.0, 3.0];
        let b = [0.004, 0.995, 2.02, 2.995, 3.006, 4.0];
        // a is shorter: each a stamp finds its nearest b stamp within 0.01.
        assert_eq!(associate(&a, &b, 0.01), (vec![0, 1, 3], vec![0, 1, 3]));
        assert_eq!(associate(&b, &a, 0.01), (vec![0, 1, 3], vec![0, 1, 3]));
    }
}
