//! Source views from the sparse model: images that share points with the reference, scored by
//! the triangulation angle at those points (a Gaussian preference around 5°, as MVSNet's view
//! selection). For a car driving forward this picks frames a few steps behind and ahead: the next
//! frame shares the most points but at angles too small to measure depth.
use planeforge_colmap::Reconstruction;
use std::collections::BTreeMap;

/// A chosen source view.
#[derive(Clone, Debug, PartialEq)]
pub struct Source {
    pub image_id: u32,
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

/// The best `k` sources of every registered image, by score (then id), keyed by image id.
pub fn select_sources(model: &Reconstruction, k: usize) -> BTreeMap<u32, Vec<Source>> {
    let centres: BTreeMap<u32, _> = model.images.iter().map(|(&id, im)| (id, im.cam_from_world.center())).collect();
    let mut acc: BTreeMap<u32, BTreeMap<u32, (f64, usize)>> = BTreeMap::new();
    for p in model.points3d.values() {
        let mut ids: Vec<u32> = p.track.iter().map(|t| t.image_id).filter(|id| centres.contains_key(id)).collect();
        ids.sort_unstable();
        ids.dedup();
        for &a in &ids {
            let ra = (p.xyz - centres[&a].coords).normalize();
            for &b in &ids {
                if a == b {
                    continue;
                }
                let rb = (p.xyz - centres[&b].coords).normalize();
                let theta = ra.dot(&rb).clamp(-1.0, 1.0).acos().to_degrees();
                let e = acc.entry(a).or_default().entry(b).or_insert((0.0, 0));
                e.0 += score(theta);
                e.1 += 1;
            }
        }
    }
    model
        .images
        .keys()
        .map(|&id| {
            let mut cands: Vec<Source> = acc
                .get(&id)
                .map(|m| {
                    m.iter()
                        .filter(|(_, &(_, n))| n >= MIN_SHARED)
                        .map(|(&b, &(s, n))| Source { image_id: b, score: s, shared_points: n })
                        .collect()
                })
                .unwrap_or_default();
            cands.sort_by(|x, y| y.score.total_cmp(&x.score).then(x.image_id.cmp(&y.image_id)));
            cands.truncate(k);
            (id, cands)
        })
        .collect()
}
