//! Colours: one stable colour per global plane id (the same plane looks the same in every frame,
//! preview and mesh), and a depth colour map.

/// HSV (h in turns, s, v in 0..1) → RGB.
pub fn hsv(h: f64, s: f64, v: f64) -> [u8; 3] {
    let h = h.rem_euclid(1.0) * 6.0;
    let i = h.floor();
    let f = h - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let (r, g, b) = match i as i32 {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    [r, g, b].map(|x| (x * 255.0).round().clamp(0.0, 255.0) as u8)
}

/// Colour of a global plane id: hues spread by the golden ratio, saturation and value varied in a
/// short cycle so that neighbouring ids differ clearly.
pub fn plane_colour(id: u32) -> [u8; 3] {
    let h = (id as f64 * 0.618_033_988_749_895 + 0.11).fract();
    let s = [0.85, 0.6, 0.95][(id % 3) as usize];
    let v = [0.95, 0.8, 0.7][((id / 3) % 3) as usize];
    hsv(h, s, v)
}

/// Depth colour map over t in 0..1: near = warm, far = dark blue (invalid depth is drawn black by
/// callers). Piecewise linear between hand-picked anchors.
pub fn depth_colour(t: f64) -> [u8; 3] {
    const ANCHORS: [[f64; 3]; 6] = [
        [250.0, 240.0, 90.0],
        [250.0, 150.0, 40.0],
        [220.0, 60.0, 60.0],
        [150.0, 40.0, 140.0],
        [60.0, 50.0, 160.0],
        [20.0, 20.0, 70.0],
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
    let x = t * (ANCHORS.len() - 1) as f64;
    let i = (x.floor() as usize).min(ANCHORS.len() - 2);
    let f = x - i as f64;
    [0, 1, 2].map(|c| (ANCHORS[i][c] * (1.0 - f) + ANCHORS[i + 1][c] * f).round() as u8)
}

/// Position of a depth on a log scale between `near` and `far`.
pub fn depth_t(z: f64, near: f64, far: f64) -> f64 {
    ((z.max(near)).ln() - near.ln()) / (far.ln() - near.ln())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_colours_are_stable_and_distinct_for_neighbours() {
        assert_eq!(plane_colour(7), plane_colour(7));
        for id in 0..200 {
            let (a, b) = (plane_colour(id), plane_colour(id + 1));
            let d: i32 = (0..3).map(|c| (a[c] as i32 - b[c] as i32).abs()).sum();
            assert!(d > 60, "ids {id} and {} look alike: {a:?} {b:?}", id + 1);
        }
        assert_eq!(hsv(0.0, 1.0, 1.0), [255, 0, 0]);
        assert_eq!(depth_colour(0.0), [250, 240, 90]);
        assert_eq!(depth_colour(1.0), [20, 20, 70]);
    }
}
