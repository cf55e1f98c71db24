//! Source views from the sparse model: images that share points with the reference, scored at
//! each shared point by the triangulation angle (a Gaussian preference around 5°, as MVSNet's
//! view selection) and ranked greedily by coverage: each next source is the one that most
//! improves the best score any chosen source gives each point. Summing scores instead would, for
//! a car driving forward, pick only frames 5-8 m ahead, where the bulk of the points sit at 5°:
//! the near road is out of their view, and the far field seen from behind is never chosen.
use planeforge_colmap::Reconstruction;
use std::collections::BTreeMap;

/// A chosen source view.
#[derive(Clone, Debug, PartialEq)]
pub struct Source {
    pub image_id: u32,
    /// What the view added to the coverage when it was ranked (then its score sum, for the
    /// views that add nothing).
    pub score: f64,
    pub shared_points: usize,
}

/// Fewest shared points for an image to be a source at all.
const MIN_SHARED: usize = 10;

fn score(theta_deg: f64) -> f64 {
    let (theta0, below, above) = (5.0, 1.0, 10.0);
    let s = if theta_deg <= theta0 { below } else { above };
    (-(theta_deg - theta0).powi(2) / (2.0 * s * s)).exp()
}

/// Candidates of one reference: per candidate image, its score at each shared point (by the
/// point's index among the reference's points).
type Scores = BTreeMap<u32, Vec<(usize, f64)>>;

/// Greedy ranking of the candidates by what each adds to the best per-point score so far; ties
/// (and the views that add nothing) by their score sum, then by id.
fn rank(cands: &Scores, points: usize, k: usize) -> Vec<Source> {
    let mut best = vec![0f64; points];
    let mut left: Vec<(u32, &Vec<(usize, f64)>, f64)> = cands
        .iter()
        .filter(|(_, s)| s.len() >= MIN_SHARED)
        .map(|(&b, s)| (b, s, s.iter().map(|&(_, v)| v).sum::<f64>()))
        .collect();
    let mut out = Vec::new();
    while out.len() < k && !left.is_empty() {
        let gain = |s: &Vec<(usize, f64)>| s.iter().map(|&(p, v)| (v - best[p]).max(0.0)).sum::<f64>();
        let (i, g) = left
            .iter()
            .enumerate()
            .map(|(i, (_, s, _))| (i, gain(s)))
            .max_by(|(i, g), (j, h)| {
                // Gains below a thousandth of a point are noise: rank those by score sum.
                let (g, h) = (if *g < 1e-3 { 0.0 } else { *g }, if *h < 1e-3 { 0.0 } else { *h });
                g.total_cmp(&h).then(left[*i].2.total_cmp(&left[*j].2)).then(left[*j].0.cmp(&left[*i].0))
            })
            .expect("left is not empty");
        let (b, s, sum) = left.swap_remove(i);
        for &(p, v) in s {
            best[p] = best[p].max(v);
        }
        out.push(Source { image_id: b, score: if g < 1e-3 { sum } else { g }, shared_points: s.len() });
    }
    out
}

/// The best `k` sources of every registered image, in rank order, keyed by image id.
pub fn select_sources(model: &Reconstruction, k: usize) -> BTreeMap<u32, Vec<Source>> {
    let centres: BTreeMap<u32, _> = model.images.iter().map(|(&id, im)| (id, im.cam_from_world.center())).collect();
    let mut acc: BTreeMap<u32, (usize, Scores)> = BTreeMap::new();
    for p in model.points3d.values() {
        let mut ids: Vec<u32> = p.track.iter().map(|t| t.image_id).filter(|id| centres.contains_key(id)).collect();
        ids.sort_unstable();
        ids.dedup();
        for &a in &ids {
            let ra = (p.xyz - centres[&a].coords).normalize();
            let (n, scores) = acc.entry(a).or_default();
            let idx = *n;
            *n += 1;
            for &b in &ids {
                if a == b {
                    continue;
                }
                let rb = (p.xyz - centres[&b].coords).normalize();
                let theta = ra.dot(&rb).clamp(-1.0, 1.0).acos().to_degrees();
                scores.entry(b).or_default().push((idx, score(theta)));
            }
        }
    }
    model.images.keys().map(|&id| (id, acc.get(&id).map(|(n, s)| rank(s, *n, k)).unwrap_or_default())).collect()
}
