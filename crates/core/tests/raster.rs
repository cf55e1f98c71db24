//! Rasterisation against hand-computed pixel sets (pixel-centre rule, even-odd per polygon, union
//! per plane, holes subtracted, clipping, scaling, degenerate and self-intersecting polygons).
use planeforge_core::labels::raster::{
    labelled_planes, labelled_planes_checked, rasterise, rasterise_checked, LabelledPlane, Mask,
};
use planeforge_core::labels::{LabelFile, Shape};
use std::collections::BTreeSet;

fn plane(regions: Vec<Vec<[f64; 2]>>, holes: Vec<Vec<[f64; 2]>>) -> LabelledPlane {
    LabelledPlane { plane_id: 1, class: "facade".into(), regions, holes }
}

fn pixels(m: &Mask) -> BTreeSet<(usize, usize)> {
    let mut s = BTreeSet::new();
    for r in 0..m.height {
        for c in 0..m.width {
            if m.get(r, c) {
                s.insert((c, r));
            }
        }
    }
    s
}

fn set(v: &[(usize, usize)]) -> BTreeSet<(usize, usize)> {
    v.iter().copied().collect()
}

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<[f64; 2]> {
    vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
}

#[test]
fn square_covers_the_four_pixels_whose_centres_are_inside() {
    let m = rasterise(&plane(vec![rect(1.0, 1.0, 3.0, 3.0)], vec![]), 6, 5, 6, 5);
    assert_eq!(pixels(&m), set(&[(1, 1), (2, 1), (1, 2), (2, 2)]));
    // The same square with its first point repeated at the end (closed ring) is the same mask.
    let mut closed = rect(1.0, 1.0, 3.0, 3.0);
    closed.push([1.0, 1.0]);
    assert_eq!(rasterise(&plane(vec![closed], vec![]), 6, 5, 6, 5), m);
}

#[test]
fn centres_on_edges_follow_the_half_open_rule() {
    // Square (0.5,0.5)-(2.5,2.5): centres 0.5 and 1.5 are inside on each axis, 2.5 is not.
    let m = rasterise(&plane(vec![rect(0.5, 0.5, 2.5, 2.5)], vec![]), 4, 4, 4, 4);
    assert_eq!(pixels(&m), set(&[(0, 0), (1, 0), (0, 1), (1, 1)]));
    // Two rectangles sharing the edge x = 2.5 split its pixels: no overlap, nothing lost.
    let a = rasterise(&plane(vec![rect(0.5, 0.5, 2.5, 2.5)], vec![]), 6, 4, 6, 4);
    let b = rasterise(&plane(vec![rect(2.5, 0.5, 4.5, 2.5)], vec![]), 6, 4, 6, 4);
    assert!(pixels(&a).is_disjoint(&pixels(&b)));
    assert_eq!(pixels(&a).len() + pixels(&b).len(), 8);
}

#[test]
fn triangle_matches_hand_computed_centres() {
    // Right triangle (0,0),(4,0),(0,4): inside iff x + y < 4 → centres (c+.5)+(r+.5) < 4 → c + r < 3
    // (c + r = 3 lies on the hypotenuse, which is a right-hand edge: outside).
    let m = rasterise(&plane(vec![vec![[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]]], vec![]), 5, 5, 5, 5);
    let want: BTreeSet<_> = (0..5).flat_map(|c| (0..5).map(move |r| (c, r))).filter(|(c, r)| c + r < 3).collect();
    assert_eq!(pixels(&m), want);
}

#[test]
fn holes_are_subtracted() {
    let m = rasterise(&plane(vec![rect(0.0, 0.0, 4.0, 4.0)], vec![rect(1.0, 1.0, 3.0, 3.0)]), 4, 4, 4, 4);
    let want: BTreeSet<_> = (0..4)
        .flat_map(|c| (0..4).map(move |r| (c, r)))
        .filter(|&(c, r)| !((1..3).contains(&c) && (1..3).contains(&r)))
        .collect();
    assert_eq!(pixels(&m), want);
    assert_eq!(m.count(), 12);
}

#[test]
fn overlapping_polygons_of_one_plane_are_united() {
    // Two 3×3 squares overlapping in a 1×1 pixel: 9 + 9 − 1 = 17 pixels (even-odd would cut the
    // overlap if the rings were one polygon; they are separate polygons, so it stays).
    let m = rasterise(&plane(vec![rect(0.0, 0.0, 3.0, 3.0), rect(2.0, 2.0, 5.0, 5.0)], vec![]), 6, 6, 6, 6);
    assert_eq!(m.count(), 17);
    assert!(m.get(2, 2));
    assert!(!m.get(0, 4) && !m.get(4, 0));
}

#[test]
fn polygons_partly_outside_are_clipped() {
    let m = rasterise(&plane(vec![rect(-10.0, 2.0, 2.0, 100.0)], vec![]), 4, 4, 4, 4);
    assert_eq!(pixels(&m), set(&[(0, 2), (1, 2), (0, 3), (1, 3)]));
    let (m, issues) = rasterise_checked(&plane(vec![rect(10.0, 10.0, 20.0, 20.0)], vec![]), 4, 4, 4, 4);
    assert_eq!(m.count(), 0);
    assert!(issues.iter().any(|i| i.message.contains("outside the image")), "{issues:?}");
}

#[test]
fn bow_tie_fills_both_lobes_and_is_reported() {
    // (0,0) → (4,4) → (4,0) → (0,4): two triangles meeting at (2,2): the left lobe is x < y < 4 − x,
    // the right lobe is 4 − x < y < x. Centres strictly inside: (0,1), (0,2), (3,1), (3,2). Centres
    // on a diagonal count where it is the left edge of a span (the right lobe's: x = 4 − y in rows
    // 0–1, x = y in rows 2–3): (3,0), (2,1), (2,2), (3,3); on the left lobe's right edges they do
    // not: (1,1), (1,2). 8 pixels, the bow-tie's area.
    let bow = vec![[0.0, 0.0], [4.0, 4.0], [4.0, 0.0], [0.0, 4.0]];
    let (m, issues) = rasterise_checked(&plane(vec![bow], vec![]), 4, 4, 4, 4);
    let want = set(&[(3, 0), (0, 1), (2, 1), (3, 1), (0, 2), (2, 2), (3, 2), (3, 3)]);
    assert_eq!(pixels(&m), want);
    assert!(issues.iter().any(|i| i.message.contains("intersects itself")), "{issues:?}");
}

#[test]
fn degenerate_polygons_give_empty_masks_and_issues() {
    for ring in [
        vec![[1.0, 1.0], [3.0, 3.0]],
        vec![[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [1.0, 1.0]],
        vec![[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]],
        vec![[1.0, 1.0], [f64::NAN, 2.0], [3.0, 1.0]],
        vec![],
    ] {
        let (m, issues) = rasterise_checked(&plane(vec![ring.clone()], vec![]), 4, 4, 4, 4);
        assert_eq!(m.count(), 0, "{ring:?}");
        assert!(issues.iter().any(|i| i.message.contains("degenerate")), "{ring:?}: {issues:?}");
    }
    // A zero-sized label image does not divide by zero.
    let (m, issues) = rasterise_checked(&plane(vec![rect(0.0, 0.0, 2.0, 2.0)], vec![]), 0, 0, 4, 4);
    assert_eq!(m.count(), 0);
    assert!(!issues.is_empty());
}

#[test]
fn coordinates_scale_to_the_mask_resolution() {
    // Label image 8×8, mask 4×4: the square (2,2)-(6,6) becomes (1,1)-(3,3).
    let m = rasterise(&plane(vec![rect(2.0, 2.0, 6.0, 6.0)], vec![]), 8, 8, 4, 4);
    assert_eq!(pixels(&m), set(&[(1, 1), (2, 1), (1, 2), (2, 2)]));
    // Non-uniform scaling: 8×4 label image into a 4×4 mask halves x only.
    let m = rasterise(&plane(vec![rect(2.0, 1.0, 6.0, 3.0)], vec![]), 8, 4, 4, 4);
    assert_eq!(pixels(&m), set(&[(1, 1), (2, 1), (1, 2), (2, 2)]));
}

fn shape(label: &str, points: Vec<[f64; 2]>, group: Option<i64>, role: Option<&str>) -> Shape {
    Shape {
        label: label.into(),
        points,
        group_id: group,
        description: None,
        shape_type: "polygon".into(),
        flags: Default::default(),
        mask: None,
        plane_id: None,
        plane: None,
        plane_frame: None,
        role: role.map(String::from),
        source: None,
        extra: Default::default(),
    }
}

#[test]
fn shapes_are_grouped_into_planes() {
    let mut file = LabelFile::new("a.jpg", 10, 10);
    file.shapes.push(shape("facade", rect(0.0, 0.0, 4.0, 4.0), Some(3), None));
    file.shapes.push(shape("road", rect(5.0, 5.0, 9.0, 9.0), None, None));
    file.shapes.push(shape("facade", rect(4.0, 0.0, 6.0, 4.0), Some(3), None));
    file.shapes.push(shape("facade", rect(1.0, 1.0, 2.0, 2.0), Some(3), Some("hole")));
    file.shapes.push(shape("tree", rect(0.0, 6.0, 2.0, 8.0), None, None));
    let mut line = shape("pole", vec![[0.0, 0.0], [1.0, 1.0]], Some(9), None);
    line.shape_type = "line".into();
    file.shapes.push(line);
    let mut rectangle = shape("sidewalk", vec![[6.0, 0.0], [8.0, 2.0]], Some(7), None);
    rectangle.shape_type = "rectangle".into();
    file.shapes.push(rectangle);

    let (planes, issues) = labelled_planes_checked(&file);
    assert_eq!(planes, labelled_planes(&file));
    let ids: Vec<u32> = planes.iter().map(|p| p.plane_id).collect();
    // Shapes without id get fresh ids above the largest used (9, from the ignored line).
    assert_eq!(ids, vec![3, 7, 10, 11]);
    let facade = &planes[0];
    assert_eq!((facade.class.as_str(), facade.regions.len(), facade.holes.len()), ("facade", 2, 1));
    let m = rasterise(facade, 10, 10, 10, 10);
    assert_eq!(m.count(), 6 * 4 - 1);
    assert!(!m.get(1, 1));
    assert_eq!(rasterise(&planes[1], 10, 10, 10, 10).count(), 4);
    assert_eq!(planes[2].class, "road");
    assert_eq!(planes[3].class, "tree");
    assert!(issues.iter().any(|i| i.shape == Some(5) && i.message.contains("not an area")), "{issues:?}");
}
