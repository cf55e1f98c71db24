//! Scene primitives and their exact ray intersections. Planar surfaces are bounded rectangles on
//! a plane (optionally cut by one half-plane, for triangles and trapezoids); a panel may carry
//! recessed openings (windows, doors) resolved analytically inside the panel's own test, so a
//! facade with dozens of windows costs one intersection. Clutter are spheres, ellipsoids and
//! vertical cylinders, all non-planar.
use super::texture::Material;
use nalgebra::{Point3, Vector3};

/// No plane: the pixel is non-planar in the ground truth.
pub const NO_PLANE: u32 = u32::MAX;

/// A recessed opening in a panel: the hole [u0,u1]×[v0,v1] leads to a back face (glass or door
/// leaf) `recess` metres behind the panel, with four reveals around it.
#[derive(Clone, Debug)]
pub struct Opening {
    pub u0: f64,
    pub u1: f64,
    pub v0: f64,
    pub v1: f64,
    pub recess: f64,
    pub back_plane: u32,
    pub back_material: Material,
    /// Reveal planes at u = u0, u = u1, v = v0, v = v1.
    pub reveal_planes: [u32; 4],
    pub reveal_material: Material,
}

/// Openings grouped into horizontal bands so a hit finds its candidates quickly.
#[derive(Clone, Debug, Default)]
pub struct OpeningBand {
    pub v0: f64,
    pub v1: f64,
    /// Sorted by u0, non-overlapping.
    pub openings: Vec<Opening>,
}

/// A bounded planar rectangle: points origin + u·a + v·b with a ∈ [0, width], b ∈ [0, height],
/// optionally restricted to clip.0·a + clip.1·b ≤ clip.2.
#[derive(Clone, Debug)]
pub struct Panel {
    pub origin: Point3<f64>,
    /// Unit in-plane axes, orthogonal.
    pub u: Vector3<f64>,
    pub v: Vector3<f64>,
    /// Unit normal of the front side (the side openings open towards).
    pub n: Vector3<f64>,
    pub width: f64,
    pub height: f64,
    pub clip: Option<(f64, f64, f64)>,
    pub plane: u32,
    pub material: Material,
    pub bands: Vec<OpeningBand>,
}

/// Where a ray met the scene.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Ray parameter; with rays (x, y, 1) in the camera frame this is z-depth.
    pub t: f64,
    /// Unit world normal, facing against the ray.
    pub normal: Vector3<f64>,
    pub plane: u32,
    pub material: Material,
    /// Surface coordinates for textures (metres on the surface; for solids the local point).
    pub uv: [f64; 2],
    /// A per-object number for texture variation.
    pub object: u32,
}

#[inline]
fn facing(n: Vector3<f64>, dir: &Vector3<f64>) -> Vector3<f64> {
    if n.dot(dir) > 0.0 {
        -n
    } else {
        n
    }
}

impl Panel {
    pub fn new(
        origin: Point3<f64>,
        u: Vector3<f64>,
        v: Vector3<f64>,
        n: Vector3<f64>,
        width: f64,
        height: f64,
        plane: u32,
        material: Material,
    ) -> Panel {
        Panel { origin, u, v, n, width, height, clip: None, plane, material, bands: Vec::new() }
    }

    /// Offset d of the panel's plane with n·X + d = 0.
    pub fn d(&self) -> f64 {
        -self.n.dot(&self.origin.coords)
    }

    pub fn corners(&self) -> [Point3<f64>; 4] {
        let a = self.u * self.width;
        let b = self.v * self.height;
        [self.origin, self.origin + a, self.origin + a + b, self.origin + b]
    }

    /// Axis-aligned bounds, including recesses behind the panel.
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let depth = self.bands.iter().flat_map(|b| b.openings.iter()).map(|o| o.recess).fold(0.0, f64::max);
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for c in self.corners() {
            for p in [c, c - self.n * depth] {
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        (lo, hi)
    }

    #[inline]
    pub fn intersect(&self, o: &Point3<f64>, dir: &Vector3<f64>, t_max: f64, object: u32) -> Option<Hit> {
        let denom = self.n.dot(dir);
        if denom.abs() < 1e-12 {
            return None;
        }
        let rel = o - self.origin;
        let t = -self.n.dot(&rel) / denom;
        if !(t > 1e-6 && t < t_max) {
            return None;
        }
        let p = rel + dir * t;
        let a = self.u.dot(&p);
        let b = self.v.dot(&p);
        if a < 0.0 || a > self.width || b < 0.0 || b > self.height {
            return None;
        }
        if let Some((ca, cb, cc)) = self.clip {
            if ca * a + cb * b > cc {
                return None;
            }
        }
        if denom < 0.0 && !self.bands.is_empty() {
            if let Some(op) = self.opening_at(a, b) {
                return self.enter_opening(op, &rel, dir, t, denom, t_max, object);
            }
        }
        Some(Hit { t, normal: facing(self.n, dir), plane: self.plane, material: self.material, uv: [a, b], object })
    }

    fn opening_at(&self, a: f64, b: f64) -> Option<&Opening> {
        for band in &self.bands {
            if b < band.v0 || b >= band.v1 {
                continue;
            }
            let i = band.openings.partition_point(|o| o.u0 <= a);
            if i > 0 {
                let op = &band.openings[i - 1];
                if a < op.u1 && b >= op.v0 && b < op.v1 {
                    return Some(op);
                }
            }
            return None;
        }
        None
    }

    /// The ray entered an opening's front at parameter `t0`: find the back face or reveal it meets.
    #[allow(clippy::too_many_arguments)]
    fn enter_opening(
        &self,
        op: &Opening,
        rel: &Vector3<f64>,
        dir: &Vector3<f64>,
        t0: f64,
        denom: f64,
        t_max: f64,
        object: u32,
    ) -> Option<Hit> {
        let (du, dv) = (self.u.dot(dir), self.v.dot(dir));
        let (au, av) = (self.u.dot(rel), self.v.dot(rel));
        // Time to the back face, then to the side walls of the recess box.
        let t_back = t0 + op.recess / -denom;
        let mut t_side = f64::INFINITY;
        let mut side = 0usize;
        if du < 0.0 {
            let t = (op.u0 - au) / du;
            if t < t_side {
                t_side = t;
                side = 0;
            }
        } else if du > 0.0 {
            let t = (op.u1 - au) / du;
            if t < t_side {
                t_side = t;
                side = 1;
            }
        }
        if dv < 0.0 {
            let t = (op.v0 - av) / dv;
            if t < t_side {
                t_side = t;
                side = 2;
            }
        } else if dv > 0.0 {
            let t = (op.v1 - av) / dv;
            if t < t_side {
                t_side = t;
                side = 3;
            }
        }
        if t_back <= t_side {
            if t_back >= t_max {
                return None;
            }
            let a = au + du * t_back;
            let b = av + dv * t_back;
            return Some(Hit {
                t: t_back,
                normal: self.n,
                plane: op.back_plane,
                material: op.back_material,
                uv: [a - op.u0, b - op.v0],
                object: object ^ ((op.u0 * 7.0) as u32).wrapping_mul(2_654_435_761),
            });
        }
        if t_side >= t_max {
            return None;
        }
        let normal = match side {
            0 => self.u,
            1 => -self.u,
            2 => self.v,
            _ => -self.v,
        };
        let depth = -self.n.dot(&(rel + dir * t_side));
        let along = if side < 2 { av + dv * t_side } else { au + du * t_side };
        Some(Hit {
            t: t_side,
            normal,
            plane: op.reveal_planes[side],
            material: op.reveal_material,
            uv: [along, depth],
            object,
        })
    }
}

/// A rotation about +z kept as its sine and cosine: every ray tests many solids, and the
/// trigonometry would otherwise dominate the render.
#[derive(Clone, Copy, Debug)]
pub struct Yaw {
    pub sin: f64,
    pub cos: f64,
}

impl From<f64> for Yaw {
    fn from(angle: f64) -> Yaw {
        let (sin, cos) = angle.sin_cos();
        Yaw { sin, cos }
    }
}

/// Non-planar clutter.
#[derive(Clone, Debug)]
pub enum Solid {
    /// Axis-aligned ellipsoid rotated by `yaw` about +z (a sphere when all radii agree).
    Ellipsoid { centre: Point3<f64>, radii: Vector3<f64>, yaw: Yaw, material: Material },
    /// Vertical cylinder with a flat top cap, standing on z = base.
    Cylinder { base: Point3<f64>, radius: f64, height: f64, material: Material },
}

impl Solid {
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        match self {
            Solid::Ellipsoid { centre, radii, .. } => {
                let r = radii.x.max(radii.y);
                let e = Vector3::new(r, r, radii.z);
                (centre - e, centre + e)
            }
            Solid::Cylinder { base, radius, height, .. } => {
                let e = Vector3::new(*radius, *radius, 0.0);
                (base - e, base + e + Vector3::new(0.0, 0.0, *height))
            }
        }
    }

    #[inline]
    pub fn intersect(&self, o: &Point3<f64>, dir: &Vector3<f64>, t_max: f64, object: u32) -> Option<Hit> {
        match self {
            Solid::Ellipsoid { centre, radii, yaw, material } => {
                let (s, c) = (yaw.sin, yaw.cos);
                let rot = |v: Vector3<f64>| Vector3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z);
                let ol = rot(o - centre).component_div(radii);
                let dl = rot(*dir).component_div(radii);
                let a = dl.norm_squared();
                let b = ol.dot(&dl);
                let cc = ol.norm_squared() - 1.0;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let mut t = (-b - sq) / a;
                if t <= 1e-6 {
                    t = (-b + sq) / a;
                }
                if !(t > 1e-6 && t < t_max) {
                    return None;
                }
                let pl = ol + dl * t;
                let nl = pl.component_div(radii);
                // Back to world: inverse yaw.
                let nw = Vector3::new(c * nl.x - s * nl.y, s * nl.x + c * nl.y, nl.z).normalize();
                let local = pl.component_mul(radii);
                Some(Hit {
                    t,
                    normal: facing(nw, dir),
                    plane: NO_PLANE,
                    material: *material,
                    uv: [local.x, local.z],
                    object,
                })
            }
            Solid::Cylinder { base, radius, height, material } => {
                let ox = o.x - base.x;
                let oy = o.y - base.y;
                let a = dir.x * dir.x + dir.y * dir.y;
                let mut best: Option<Hit> = None;
                if a > 1e-18 {
                    let b = ox * dir.x + oy * dir.y;
                    let cc = ox * ox + oy * oy - radius * radius;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        if t > 1e-6 && t < t_max {
                            let z = o.z + dir.z * t - base.z;
                            if (0.0..=*height).contains(&z) {
                                let px = ox + dir.x * t;
                                let py = oy + dir.y * t;
                                let n = Vector3::new(px / radius, py / radius, 0.0);
                                best = Some(Hit {
                                    t,
                                    normal: facing(n, dir),
                                    plane: NO_PLANE,
                                    material: *material,
                                    uv: [py.atan2(px) * radius, z],
                                    object,
                                });
                            }
                        }
                    }
                }
                if best.is_none() && dir.z.abs() > 1e-12 {
                    let t = (base.z + height - o.z) / dir.z;
                    if t > 1e-6 && t < t_max {
                        let px = ox + dir.x * t;
                        let py = oy + dir.y * t;
                        if px * px + py * py <= radius * radius {
                            best = Some(Hit {
                                t,
                                normal: facing(Vector3::z(), dir),
                                plane: NO_PLANE,
                                material: *material,
                                uv: [px, py],
                                object,
                            });
                        }
                    }
                }
                best
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall() -> Panel {
        // Facade in the plane y = 5 facing −y (towards the origin), 10 m wide, 6 m high.
        Panel::new(
            Point3::new(-5.0, 5.0, 0.0),
            Vector3::x(),
            Vector3::z(),
            -Vector3::y(),
            10.0,
            6.0,
            1,
            Material::Plaster { tint: 0 },
        )
    }

    #[test]
    fn panel_hit_depth_and_bounds() {
        let p = wall();
        let o = Point3::new(0.0, 0.0, 1.5);
        let h = p.intersect(&o, &Vector3::new(0.1, 1.0, 0.2), 1e9, 0).unwrap();
        assert!((h.t - 5.0).abs() < 1e-12);
        assert_eq!(h.plane, 1);
        assert!(h.normal.dot(&Vector3::y()) < 0.0);
        // Misses beyond the rectangle and behind the origin.
        assert!(p.intersect(&o, &Vector3::new(2.0, 1.0, 0.0), 1e9, 0).is_none());
        assert!(p.intersect(&o, &Vector3::new(0.0, -1.0, 0.0), 1e9, 0).is_none());
        assert!(p.intersect(&o, &Vector3::new(0.0, 1.0, 0.0), 4.0, 0).is_none());
    }

    #[test]
    fn opening_leads_to_back_face_or_reveal() {
        let mut p = wall();
        p.bands.push(OpeningBand {
            v0: 1.0,
            v1: 3.0,
            openings: vec![Opening {
                u0: 4.0,
                u1: 6.0,
                v0: 1.0,
                v1: 3.0,
                recess: 0.3,
                back_plane: 2,
                back_material: Material::Glass { tint: 0, w_dm: 20, h_dm: 20 },
                reveal_planes: [3, 4, 5, 6],
                reveal_material: Material::Plaster { tint: 0 },
            }],
        });
        let o = Point3::new(0.0, 0.0, 2.0);
        // Straight in: the glass, 0.3 m behind the facade.
        let h = p.intersect(&o, &Vector3::new(0.0, 1.0, 0.0), 1e9, 0).unwrap();
        assert_eq!(h.plane, 2);
        assert!((h.t - 5.3).abs() < 1e-12);
        // Steeply to the right through the opening's right half: the reveal at u = u1 (x = 1).
        let dir = Vector3::new(0.19, 1.0, 0.0);
        let h = p.intersect(&o, &dir, 1e9, 0).unwrap();
        assert_eq!(h.plane, 4);
        let x = o + dir * h.t;
        assert!((x.x - 1.0).abs() < 1e-9 && x.y > 5.0 && x.y < 5.3);
        assert!(h.normal.dot(&Vector3::x()) < 0.0);
        // Outside the opening the wall itself.
        let h = p.intersect(&o, &Vector3::new(0.5, 1.0, 0.0), 1e9, 0).unwrap();
        assert_eq!(h.plane, 1);
    }

    #[test]
    fn solids_hit_their_surfaces() {
        let s = Solid::Ellipsoid {
            centre: Point3::new(10.0, 0.0, 0.0),
            radii: Vector3::new(2.0, 1.0, 1.0),
            yaw: std::f64::consts::FRAC_PI_2.into(),
            material: Material::Foliage { tint: 0 },
        };
        // Rotated by 90°: the long axis is along y, so along x the half-extent is 1.
        let h = s.intersect(&Point3::origin(), &Vector3::x(), 1e9, 0).unwrap();
        assert!((h.t - 9.0).abs() < 1e-9, "{}", h.t);
        assert!((h.normal - (-Vector3::x())).norm() < 1e-9);
        let c = Solid::Cylinder {
            base: Point3::new(5.0, 0.0, 0.0),
            radius: 0.5,
            height: 3.0,
            material: Material::Metal { tint: 0 },
        };
        let h = c.intersect(&Point3::new(0.0, 0.0, 1.0), &Vector3::x(), 1e9, 0).unwrap();
        assert!((h.t - 4.5).abs() < 1e-9);
        assert!(c.intersect(&Point3::new(0.0, 0.0, 4.0), &Vector3::x(), 1e9, 0).is_none());
        let h = c.intersect(&Point3::new(5.0, 0.0, 10.0), &-Vector3::z(), 1e9, 0).unwrap();
        assert!((h.t - 7.0).abs() < 1e-9);
    }
}
