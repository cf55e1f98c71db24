//! The street: a sequence of straight blocks joined by intersections (where the street may bend a
//! few degrees), raised sidewalks with kerbs, buildings on both sides with varied set-backs,
//! heights and slight yaw, recessed windows and doors, side streets at every intersection,
//! mansard roofs and ramps, and clutter (trees, lamp posts, parked cars).
//!
//! World frame: metres, z up; the street starts along +x. Every planar surface references a
//! ground-truth plane (class, unit normal towards the side it is seen from, offset d with
//! n·X + d = 0); plane 0 is the road, z = 0.
use super::prim::{Opening, OpeningBand, Panel, Solid};
use super::texture::Material;
use nalgebra::{Point2, Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// A ground-truth plane of the street.
#[derive(Clone, Debug, PartialEq)]
pub struct StreetPlane {
    pub class: &'static str,
    pub n: Vector3<f64>,
    pub d: f64,
}

/// One straight stretch of the main street between intersections (or a dead end).
#[derive(Clone, Debug)]
pub struct Block {
    /// Centreline start (world xy) and unit direction along the street.
    pub origin: Point2<f64>,
    pub heading: f64,
    pub length: f64,
    /// Centreline arc length at `origin`.
    pub s0: f64,
}

impl Block {
    pub fn tangent(&self) -> Vector2<f64> {
        Vector2::new(self.heading.cos(), self.heading.sin())
    }
    pub fn left(&self) -> Vector2<f64> {
        Vector2::new(-self.heading.sin(), self.heading.cos())
    }
    /// Block coordinates (along, across-to-the-left) of a world point.
    pub fn local(&self, x: f64, y: f64) -> (f64, f64) {
        let r = Vector2::new(x - self.origin.x, y - self.origin.y);
        (r.dot(&self.tangent()), r.dot(&self.left()))
    }
    /// World point at block coordinates (along a, across b, height z).
    pub fn world(&self, a: f64, b: f64, z: f64) -> Point3<f64> {
        let p = self.origin + self.tangent() * a + self.left() * b;
        Point3::new(p.x, p.y, z)
    }
    pub fn t3(&self) -> Vector3<f64> {
        let t = self.tangent();
        Vector3::new(t.x, t.y, 0.0)
    }
    pub fn l3(&self) -> Vector3<f64> {
        let l = self.left();
        Vector3::new(l.x, l.y, 0.0)
    }
}

/// The centreline: straight blocks and circular arcs across intersections, by arc length.
#[derive(Clone, Debug)]
pub struct Centreline {
    pub blocks: Vec<Block>,
    /// Intersection k joins block k and k + 1: its arc starts at blocks[k] end.
    pub arcs: Vec<(f64, f64)>, // (arc length, heading change)
}

impl Centreline {
    /// Position and heading at arc length s (clamped to the street).
    pub fn at(&self, s: f64) -> (Point2<f64>, f64) {
        for (k, b) in self.blocks.iter().enumerate() {
            let end = b.s0 + b.length;
            if s <= end || k + 1 == self.blocks.len() {
                let a = (s - b.s0).clamp(-200.0, b.length + 200.0);
                return (b.origin + b.tangent() * a, b.heading);
            }
            let (len, delta) = self.arcs[k];
            if s <= end + len {
                let sigma = s - end;
                let p0 = b.origin + b.tangent() * b.length;
                let h0 = b.heading;
                if delta.abs() < 1e-9 {
                    return (p0 + b.tangent() * sigma, h0);
                }
                let kappa = delta / len;
                let h = h0 + kappa * sigma;
                let p = Point2::new(p0.x + (h.sin() - h0.sin()) / kappa, p0.y - (h.cos() - h0.cos()) / kappa);
                return (p, h);
            }
        }
        unreachable!("centreline has at least one block")
    }
}

/// Everything the renderer and the ground truth need about a street.
#[derive(Clone, Debug)]
pub struct Street {
    pub planes: Vec<StreetPlane>,
    pub panels: Vec<Panel>,
    pub solids: Vec<Solid>,
    pub centreline: Centreline,
    /// Kerb-to-kerb half width, sidewalk width, kerb height, parking lane width.
    pub half_width: f64,
    pub sidewalk: f64,
    pub kerb: f64,
    pub parking: f64,
    /// Unit vector towards the sun.
    pub sun: Vector3<f64>,
    /// Highest point of any surface.
    pub top: f64,
}

/// Street extent along the centreline (arc length), chosen so the camera never looks past it.
#[derive(Clone, Copy, Debug)]
pub struct Extent {
    pub s_min: f64,
    pub s_max: f64,
}

struct Builder {
    rng: Pcg64,
    planes: Vec<StreetPlane>,
    panels: Vec<Panel>,
    solids: Vec<Solid>,
}

/// Which way a row of buildings faces: +1 on the left of the driving direction, −1 on the right.
type Side = f64;

struct Floors {
    ground: f64,
    upper: f64,
    count: usize,
}

struct Style {
    wall: Material,
    frame: u8,
    shop: bool,
    spacing: f64,
    win_w: f64,
    win_h: f64,
    recess: f64,
    door_tint: u8,
}

impl Builder {
    fn plane(&mut self, class: &'static str, n: Vector3<f64>, point: Point3<f64>) -> u32 {
        let n = n.normalize();
        self.planes.push(StreetPlane { class, n, d: -n.dot(&point.coords) });
        (self.planes.len() - 1) as u32
    }

    /// A rectangle with its own plane: origin, axes u (width) and v (height), front normal n.
    #[allow(clippy::too_many_arguments)]
    fn rect(
        &mut self,
        class: &'static str,
        origin: Point3<f64>,
        u: Vector3<f64>,
        v: Vector3<f64>,
        n: Vector3<f64>,
        w: f64,
        h: f64,
        m: Material,
    ) -> usize {
        let id = self.plane(class, n, origin);
        self.panels.push(Panel::new(origin, u, v, n, w, h, id, m));
        self.panels.len() - 1
    }

    fn style(&mut self) -> Style {
        let r = &mut self.rng;
        let wall = if r.random_bool(0.45) {
            Material::Brick { tint: r.random_range(0..5) }
        } else {
            Material::Plaster { tint: r.random_range(0..7) }
        };
        let spacing = r.random_range(2.3..3.3);
        let win_w = r.random_range(0.9..1.45f64).min(spacing - 0.7);
        Style {
            wall,
            frame: r.random_range(0..4),
            shop: r.random_bool(0.5),
            spacing,
            win_w,
            win_h: r.random_range(1.3..1.8),
            recess: r.random_range(0.12..0.26),
            door_tint: r.random_range(0..4),
        }
    }

    fn floors(&mut self) -> Floors {
        let count = self.rng.random_range(1..=6usize);
        Floors { ground: self.rng.random_range(3.6..4.6), upper: self.rng.random_range(2.9..3.4), count }
    }

    /// Cuts windows (and a ground floor of shop windows or a door and windows) into a facade
    /// panel; every opening gets its own back plane and four reveal planes.
    fn add_openings(&mut self, pi: usize, floors: &Floors, style: &Style, ground_floor: bool) {
        let (origin, u, v, n, width, height) = {
            let p = &self.panels[pi];
            (p.origin, p.u, p.v, p.n, p.width, p.height)
        };
        let d_front = -n.dot(&origin.coords);
        let cols = ((width - 0.8) / style.spacing).floor() as i64;
        if cols < 1 {
            return;
        }
        let margin = (width - cols as f64 * style.spacing) / 2.0;
        let mut bands = Vec::new();
        let add = |b: &mut Builder, band: &mut OpeningBand, u0: f64, u1: f64, v0: f64, v1: f64, kind: u8| {
            let (class, recess, back) = match kind {
                0 => (
                    "window",
                    style.recess,
                    Material::Glass { tint: style.frame, w_dm: dm(u1 - u0), h_dm: dm(v1 - v0) },
                ),
                1 => (
                    "window",
                    style.recess.min(0.15),
                    Material::ShopGlass { tint: style.frame, w_dm: dm(u1 - u0), h_dm: dm(v1 - v0) },
                ),
                _ => (
                    "door",
                    style.recess + 0.15,
                    Material::Door { tint: style.door_tint, w_dm: dm(u1 - u0), h_dm: dm(v1 - v0) },
                ),
            };
            b.planes.push(StreetPlane { class, n, d: d_front + recess });
            let back_plane = (b.planes.len() - 1) as u32;
            let su = u.dot(&origin.coords);
            let sv = v.dot(&origin.coords);
            let mut reveal = |nn: Vector3<f64>, d: f64| {
                b.planes.push(StreetPlane { class: "reveal", n: nn, d });
                (b.planes.len() - 1) as u32
            };
            let reveal_planes =
                [reveal(u, -(su + u0)), reveal(-u, su + u1), reveal(v, -(sv + v0)), reveal(-v, sv + v1)];
            band.openings.push(Opening {
                u0,
                u1,
                v0,
                v1,
                recess,
                back_plane,
                back_material: back,
                reveal_planes,
                reveal_material: style.wall,
            });
        };
        if ground_floor {
            let mut band = OpeningBand { v0: 0.0, v1: floors.ground, openings: Vec::new() };
            let door_col = self.rng.random_range(0..cols);
            for c in 0..cols {
                let centre = margin + (c as f64 + 0.5) * style.spacing;
                if c == door_col {
                    let w = self.rng.random_range(1.1..1.7f64).min(style.spacing - 0.4);
                    let h = self.rng.random_range(2.3..2.6f64).min(floors.ground - 0.4);
                    add(self, &mut band, centre - w / 2.0, centre + w / 2.0, 0.0, h, 2);
                } else if style.shop {
                    let w = (style.spacing - 0.45).min(2.9);
                    add(self, &mut band, centre - w / 2.0, centre + w / 2.0, 0.45, floors.ground - 0.6, 1);
                } else {
                    let w = style.win_w;
                    add(self, &mut band, centre - w / 2.0, centre + w / 2.0, 0.9, 0.9 + style.win_h, 0);
                }
            }
            bands.push(band);
        }
        for f in 0..floors.count {
            let base = floors.ground + f as f64 * floors.upper;
            if base + 0.9 + style.win_h > height - 0.3 {
                break;
            }
            let mut band = OpeningBand { v0: base, v1: base + floors.upper, openings: Vec::new() };
            for c in 0..cols {
                let centre = margin + (c as f64 + 0.5) * style.spacing;
                let w = style.win_w;
                add(self, &mut band, centre - w / 2.0, centre + w / 2.0, base + 0.9, base + 0.9 + style.win_h, 0);
            }
            bands.push(band);
        }
        self.panels[pi].bands = bands;
    }

    /// A building whose front faces the street: front facade from block coordinates (a0, b) to
    /// (a1, b) (rotated by `yaw` about its middle), side walls going back `depth`, optional
    /// mansard roof. `corner` = which end faces a side street (its side wall gets windows).
    #[allow(clippy::too_many_arguments)]
    fn building(
        &mut self,
        blk: &Block,
        side: Side,
        a0: f64,
        a1: f64,
        b: f64,
        yaw: f64,
        depth: f64,
        base_z: f64,
        corner: (bool, bool),
    ) -> (Point3<f64>, Vector3<f64>, Vector3<f64>) {
        let floors = self.floors();
        let style = self.style();
        let mansard = self.rng.random_bool(0.3);
        let height = floors.ground + floors.count as f64 * floors.upper + if mansard { 0.3 } else { 0.7 };
        // Facade line in world: through the middle, direction rotated by yaw. `toward` = the
        // road side.
        let mid = blk.world((a0 + a1) / 2.0, side * b, base_z);
        let t = blk.t3();
        let toward = -blk.l3() * side;
        let (s, c) = yaw.sin_cos();
        let along = (t * c + toward * s).normalize();
        let n = Vector3::z().cross(&along).normalize();
        let n = if n.dot(&toward) < 0.0 { -n } else { n };
        let half = (a1 - a0) / 2.0;
        let start = mid - along * half;
        let w = a1 - a0;
        let up = Vector3::z();
        let front = self.rect("facade", start, along, up, n, w, height, style.wall);
        self.add_openings(front, &floors, &style, true);
        // Side walls: at the start end facing −along, at the far end facing +along.
        let back = -n;
        for (end, corner_here) in [(0.0, corner.0), (w, corner.1)] {
            let origin = start + along * end;
            let facing = if end == 0.0 { -along } else { along };
            let wall = self.rect("facade", origin, back, up, facing, depth, height, style.wall);
            if corner_here {
                let floors_side = Floors { ground: floors.ground, upper: floors.upper, count: floors.count };
                // Openings are laid out along the wall's u axis (going back from the street).
                self.add_openings(wall, &floors_side, &style, true);
            }
        }
        if mansard {
            let alpha = self.rng.random_range(58f64..72.0).to_radians();
            let slant = self.rng.random_range(2.5..3.6);
            let top = start + up * height;
            let v_r = (back * alpha.cos() + up * alpha.sin()).normalize();
            let n_r = (n * alpha.sin() + up * alpha.cos()).normalize();
            let tint = self.rng.random_range(0..2);
            self.rect("roof", top, along, v_r, n_r, w, slant, Material::Roof { tint });
            let (run, rise) = (slant * alpha.cos(), slant * alpha.sin());
            for (end, facing) in [(0.0, -along), (w, along)] {
                let origin = top + along * end;
                let i = self.rect("facade", origin, back, up, facing, run, rise, style.wall);
                self.panels[i].clip = Some((-rise / run, 1.0, 0.0));
            }
        }
        (start, along, n)
    }

    /// Buildings along one side of a block between a_start and a_end.
    #[allow(clippy::too_many_arguments)]
    fn row(
        &mut self,
        blk: &Block,
        side: Side,
        a_start: f64,
        a_end: f64,
        front_b: f64,
        far_b: f64,
        base_z: f64,
        corners: (bool, bool),
        ramp_here: bool,
    ) {
        let mut a = a_start;
        let mut first = true;
        let mut ramp_done = !ramp_here;
        while a_end - a > 3.0 {
            let mut w = self.rng.random_range(7.0..22.0);
            if a_end - (a + w) < 7.0 {
                w = a_end - a;
            }
            let last = a + w >= a_end - 1e-9;
            let corner_start = first && corners.0;
            let corner_end = last && corners.1;
            let is_corner = corner_start || corner_end;
            let mut setback: f64 =
                if is_corner || self.rng.random_bool(0.45) { 0.0 } else { self.rng.random_range(0.3..2.6) };
            let mut yaw = 0.0;
            if !is_corner && self.rng.random_bool(0.45) {
                yaw = self.rng.random_range(-3.5f64..3.5).to_radians();
                setback = setback.max((yaw.sin().abs() * w / 2.0) + 0.15);
            }
            let wants_ramp = !ramp_done && !is_corner && w > 9.0;
            if wants_ramp {
                yaw = 0.0;
            }
            let depth = if is_corner {
                (far_b - 3.0 - (front_b + setback)).max(10.0)
            } else {
                self.rng.random_range(9.0..15.0)
            };
            // The side walls' "start" end is at a0 (towards −along). For the right side the
            // facade's along axis still points along +t, so a0 is the start end on both sides.
            let (start, along, n) =
                self.building(blk, side, a, a + w, front_b + setback, yaw, depth, base_z, (corner_start, corner_end));
            if wants_ramp {
                self.ramp(start, along, n, w, base_z);
                ramp_done = true;
            }
            first = false;
            a += w;
            if !last && self.rng.random_bool(0.12) {
                a += self.rng.random_range(2.0..6.0);
            }
        }
    }

    /// A wheelchair ramp along a facade: sloped top, a triangular side facing the street and a
    /// vertical end at the high end.
    fn ramp(&mut self, start: Point3<f64>, along: Vector3<f64>, n: Vector3<f64>, facade_w: f64, base_z: f64) {
        let len = 4.0;
        let width = 1.3;
        let rise = 0.45;
        let a0 = self.rng.random_range(0.5..(facade_w - len - 0.5));
        let beta = (rise / len).atan();
        let up = Vector3::z();
        let o = start + along * a0;
        let o = Point3::new(o.x, o.y, base_z);
        let u_r = (along * beta.cos() + up * beta.sin()).normalize();
        let n_r = (-along * beta.sin() + up * beta.cos()).normalize();
        self.rect("ramp", o, u_r, n, n_r, len / beta.cos(), width, Material::Kerb);
        let side_o = o + n * width;
        let i = self.rect("wall", side_o, along, up, n, len, rise, Material::Kerb);
        self.panels[i].clip = Some((-rise / len, 1.0, 0.0));
        let end_o = o + along * len;
        self.rect("wall", end_o, n, up, along, width, rise, Material::Kerb);
    }

    /// A transverse building closing a view (street ends, far ends of side streets), centred at
    /// `centre` with its front facing `facing`.
    fn closing(&mut self, centre: Point3<f64>, facing: Vector3<f64>, width: f64) {
        let floors = Floors { ground: 4.0, upper: 3.1, count: self.rng.random_range(3..6) };
        let style = self.style();
        let height = floors.ground + floors.count as f64 * floors.upper + 0.7;
        let along = Vector3::z().cross(&facing).normalize();
        let start = centre - along * (width / 2.0);
        let i = self.rect("facade", start, along, Vector3::z(), facing, width, height, style.wall);
        self.add_openings(i, &floors, &style, true);
    }
}

fn dm(x: f64) -> u8 {
    (x * 10.0).round().clamp(1.0, 255.0) as u8
}

/// Builds the street for `seed`, covering centreline arc lengths `extent`.
pub fn build(seed: u64, extent: Extent) -> Street {
    let mut rng = Pcg64::seed_from_u64(seed ^ 0x5eed_0f_57ee7);
    let half_width = rng.random_range(5.2..6.6);
    let sidewalk = rng.random_range(2.8..4.5);
    let kerb = rng.random_range(0.12..0.17);
    let parking = 2.0;
    let sun_az = rng.random_range(0.0..std::f64::consts::TAU);
    let sun_el = rng.random_range(28f64..55.0).to_radians();
    let sun = Vector3::new(sun_el.cos() * sun_az.cos(), sun_el.cos() * sun_az.sin(), sun_el.sin());

    // Blocks and intersections along the centreline.
    let mut blocks = Vec::new();
    let mut arcs = Vec::new();
    let mut side_widths = Vec::new();
    let mut s = extent.s_min;
    let mut origin = Point2::new(0.0, 0.0);
    let mut heading: f64 = 0.0;
    loop {
        let length = rng.random_range(45.0..85.0);
        blocks.push(Block { origin, heading, length, s0: s });
        s += length;
        if s >= extent.s_max {
            break;
        }
        let w_side: f64 = rng.random_range(8.0..11.0);
        let delta: f64 = if rng.random_bool(0.3) { 0.0 } else { rng.random_range(-6f64..6.0).to_radians() };
        let blk = blocks.last().expect("pushed above");
        let end = blk.origin + blk.tangent() * blk.length;
        let centre = end + blk.tangent() * (w_side / 2.0);
        let new_heading = heading + delta;
        let t_new = Vector2::new(new_heading.cos(), new_heading.sin());
        origin = centre + t_new * (w_side / 2.0);
        let arc_len =
            if delta.abs() < 1e-9 { w_side } else { (w_side / 2.0) / (delta / 2.0).tan().abs() * delta.abs() };
        arcs.push((arc_len, delta));
        side_widths.push(w_side);
        s += arc_len;
        heading = new_heading;
    }
    // Shift so the camera path's s = 0 is at the world origin.
    let (p0, _) = Centreline { blocks: blocks.clone(), arcs: arcs.clone() }.at(0.0);
    for b in &mut blocks {
        b.origin -= p0.coords;
    }
    let centreline = Centreline { blocks, arcs };

    let mut bld = Builder { rng, planes: Vec::new(), panels: Vec::new(), solids: Vec::new() };
    bld.planes.push(StreetPlane { class: "road", n: Vector3::z(), d: 0.0 });

    let nb = centreline.blocks.len();
    let far_b = half_width + sidewalk + 45.0;
    let front_b = half_width + sidewalk;
    // A couple of ramps on random blocks.
    let ramp_blocks: Vec<(usize, usize)> =
        (0..2).map(|_| (bld.rng.random_range(0..nb), bld.rng.random_range(0..2usize))).collect();
    for k in 0..nb {
        let blk = centreline.blocks[k].clone();
        let starts_at_crossing = k > 0;
        let ends_at_crossing = k + 1 < nb;
        for (si, side) in [(0usize, -1.0f64), (1, 1.0)] {
            let up = Vector3::z();
            let toward = -blk.l3() * side;
            let t = blk.t3();
            // Sidewalk: one panel from the kerb back to the far edge (also under buildings, so
            // gaps between buildings show ground), with kerbs where it meets the road.
            let sw_plane = bld.plane("sidewalk", up, blk.world(0.0, 0.0, kerb));
            let (o, u) = if side > 0.0 {
                (blk.world(0.0, half_width, kerb), t)
            } else {
                (blk.world(blk.length, -half_width, kerb), -t)
            };
            let v = -toward;
            bld.panels.push(Panel::new(
                o,
                u,
                v,
                up,
                blk.length,
                far_b - half_width - 2.0,
                sw_plane,
                Material::Paving { tint: bld.rng.random_range(0..6) },
            ));
            let kerb_o = blk.world(0.0, side * half_width, 0.0);
            bld.rect("kerb", kerb_o, t, up, toward, blk.length, kerb, Material::Kerb);
            if starts_at_crossing {
                let o = blk.world(0.0, side * half_width, 0.0);
                bld.rect("kerb", o, -toward, up, -t, far_b - half_width - 2.0, kerb, Material::Kerb);
            }
            if ends_at_crossing {
                let o = blk.world(blk.length, side * half_width, 0.0);
                bld.rect("kerb", o, -toward, up, t, far_b - half_width - 2.0, kerb, Material::Kerb);
            }
            let side_w = 2.5;
            let a_start = if starts_at_crossing { side_w } else { 0.0 };
            let a_end = if ends_at_crossing { blk.length - side_w } else { blk.length };
            let ramp_here = ramp_blocks.contains(&(k, si));
            bld.row(
                &blk,
                side,
                a_start,
                a_end,
                front_b,
                far_b,
                kerb,
                (starts_at_crossing, ends_at_crossing),
                ramp_here,
            );
            clutter(&mut bld, &blk, side, half_width, kerb, parking);
        }
        // Far ends of the side streets.
        if ends_at_crossing {
            let w_side = side_widths[k];
            let next = &centreline.blocks[k + 1];
            let h_mid = (blk.heading + next.heading) / 2.0;
            let end = blk.origin + blk.tangent() * blk.length;
            let centre = end + blk.tangent() * (w_side / 2.0);
            let left = Vector3::new(-h_mid.sin(), h_mid.cos(), 0.0);
            for side in [-1.0, 1.0] {
                let c = Point3::new(centre.x, centre.y, 0.0) + left * (side * far_b);
                bld.closing(c, -left * side, w_side + 2.0 * 2.5 + 24.0);
            }
        }
    }
    // Dead ends: a sidewalk strip and a building across the street at both ends.
    for (blk, at_end) in [(centreline.blocks[0].clone(), false), (centreline.blocks[nb - 1].clone(), true)] {
        let dir = if at_end { blk.t3() } else { -blk.t3() };
        let a = if at_end { blk.length } else { 0.0 };
        let strip = 4.0;
        let half = half_width + sidewalk + 20.0;
        let up = Vector3::z();
        let left = up.cross(&dir);
        let o = blk.world(a, 0.0, kerb) - left * half;
        let o = o + Vector3::zeros();
        let sw = bld.plane("sidewalk", up, o);
        bld.panels.push(Panel::new(o, left, dir, up, 2.0 * half, strip, sw, Material::Paving { tint: 1 }));
        let ko = blk.world(a, 0.0, 0.0) - left * half_width;
        bld.rect("kerb", ko, left, up, -dir, 2.0 * half_width, kerb, Material::Kerb);
        let c = blk.world(a, 0.0, kerb) + dir * strip;
        bld.closing(c, -dir, 2.0 * half);
    }
    let top =
        bld.panels.iter().map(|p| p.bounds().1.z).chain(bld.solids.iter().map(|s| s.bounds().1.z)).fold(0.0, f64::max);
    Street {
        planes: bld.planes,
        panels: bld.panels,
        solids: bld.solids,
        centreline,
        half_width,
        sidewalk,
        kerb,
        parking,
        sun,
        top,
    }
}

/// Trees and lamp posts on the sidewalk, parked cars along the kerb.
fn clutter(bld: &mut Builder, blk: &Block, side: Side, half_width: f64, kerb: f64, parking: f64) {
    let r = &mut bld.rng;
    let mut solids = Vec::new();
    if r.random_bool(0.6) {
        let mut a = r.random_range(4.0..9.0);
        let tint = r.random_range(0..3);
        while a < blk.length - 4.0 {
            let trunk_h = r.random_range(2.4..3.2);
            let b = side * (half_width + 0.9);
            let base = blk.world(a, b, kerb);
            solids.push(Solid::Cylinder {
                base,
                radius: r.random_range(0.12..0.2),
                height: trunk_h + 0.8,
                material: Material::Bark,
            });
            for _ in 0..3 {
                let c = blk.world(
                    a + r.random_range(-0.7..0.7),
                    b + r.random_range(-0.4..0.4),
                    kerb + trunk_h + r.random_range(0.9..1.9),
                );
                let rad = r.random_range(1.2..1.9);
                solids.push(Solid::Ellipsoid {
                    centre: c,
                    radii: Vector3::new(rad, rad * r.random_range(0.8..1.0), rad * r.random_range(0.75..0.95)),
                    yaw: r.random_range(0.0..3.14).into(),
                    material: Material::Foliage { tint },
                });
            }
            a += r.random_range(8.0..12.5);
        }
    }
    let mut a = r.random_range(3.0..15.0);
    while a < blk.length - 2.0 {
        let base = blk.world(a, side * (half_width + 0.35), kerb);
        solids.push(Solid::Cylinder { base, radius: 0.07, height: 6.2, material: Material::Metal { tint: 0 } });
        let head = blk.world(a, side * (half_width - 0.2), kerb + 6.25);
        solids.push(Solid::Ellipsoid {
            centre: head,
            radii: Vector3::new(0.35, 0.2, 0.1),
            yaw: blk.heading.into(),
            material: Material::Metal { tint: 2 },
        });
        a += r.random_range(22.0..32.0);
    }
    if parking > 0.0 {
        let mut a = r.random_range(2.0..6.0);
        while a < blk.length - 9.0 {
            let len: f64 = r.random_range(3.9..4.8);
            if r.random_bool(0.7) {
                let c = blk.world(a + len / 2.0, side * (half_width - 1.05), 0.0);
                let yaw = blk.heading + r.random_range(-2f64..2.0).to_radians();
                let tint = r.random_range(0..8u8);
                let fwd = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
                let side_v = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
                solids.push(Solid::Ellipsoid {
                    centre: c + Vector3::new(0.0, 0.0, 0.66),
                    radii: Vector3::new(len / 2.0, 0.88, 0.44),
                    yaw: yaw.into(),
                    material: Material::CarPaint { tint },
                });
                solids.push(Solid::Ellipsoid {
                    centre: c - fwd * (0.08 * len) + Vector3::new(0.0, 0.0, 1.02),
                    radii: Vector3::new(len * 0.3, 0.78, 0.4),
                    yaw: yaw.into(),
                    material: Material::CarCabin { tint },
                });
                for (f, s) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                    solids.push(Solid::Ellipsoid {
                        centre: c + fwd * (f * len * 0.32) + side_v * (s * 0.74) + Vector3::new(0.0, 0.0, 0.33),
                        radii: Vector3::new(0.33, 0.13, 0.33),
                        yaw: yaw.into(),
                        material: Material::Metal { tint: 3 },
                    });
                }
            }
            a += len + r.random_range(0.8..2.5);
        }
    }
    bld.solids.extend(solids);
}
