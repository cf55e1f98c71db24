//! The car's drive: speed that changes smoothly, a lane followed with a little wander, gentle
//! turns where the street bends, suspension pitch and roll; optionally out and back to the start
//! with a U-turn. Poses are COLMAP `cam_from_world` in the metric world frame.
use super::layout::{Centreline, Extent};
use nalgebra::{Matrix3, Point2, Rotation3, UnitQuaternion, Vector3};
use planeforge_colmap::Pose;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::f64::consts::{PI, TAU};

/// The drive, independent of the street: distance travelled at every frame and the motion
/// wobbles.
#[derive(Clone, Debug)]
pub struct Drive {
    /// Path length at each frame (metres from the start).
    pub sigma: Vec<f64>,
    /// Length of the forward leg before the U-turn (the whole path when not looping).
    pub forward: f64,
    pub looped: bool,
    /// Lateral distance of the lane centre from the centreline.
    pub lane: f64,
    pub fps: f64,
    height: f64,
    pitch: f64,
    wobble: [f64; 6],
}

/// Speed profile (m/s) at time t: a slow swell and a faster ripple around a cruising speed.
struct Speed {
    mean: f64,
    a: [f64; 2],
    period: [f64; 2],
    phase: [f64; 2],
}

impl Speed {
    fn at(&self, t: f64) -> f64 {
        let mut v = self.mean;
        for i in 0..2 {
            v += self.a[i] * (TAU * t / self.period[i] + self.phase[i]).sin();
        }
        v.max(1.5)
    }
}

impl Drive {
    pub fn new(seed: u64, frames: usize, fps: f64, looped: bool, lane: f64) -> Drive {
        let mut rng = Pcg64::seed_from_u64(seed ^ 0xd21e_u64);
        let speed = Speed {
            mean: rng.random_range(6.0..9.0),
            a: [rng.random_range(1.5..3.0), rng.random_range(0.4..1.0)],
            period: [rng.random_range(6.0..12.0), rng.random_range(2.5..4.0)],
            phase: [rng.random_range(0.0..TAU), rng.random_range(0.0..TAU)],
        };
        let height = rng.random_range(1.45..1.7);
        let pitch = rng.random_range(2.0f64..5.0).to_radians();
        let wobble = [
            rng.random_range(0.0..TAU),
            rng.random_range(0.0..TAU),
            rng.random_range(0.0..TAU),
            rng.random_range(0.0..TAU),
            rng.random_range(30.0..60.0),
            rng.random_range(4.0..7.0),
        ];
        let dt = 1.0 / fps;
        let simulate = |forward: Option<f64>| -> Vec<f64> {
            let mut sigma = Vec::with_capacity(frames);
            let mut s = 0.0;
            for i in 0..frames {
                sigma.push(s);
                let mut v = speed.at(i as f64 * dt);
                if let Some(d) = forward {
                    // Slow down into and out of the U-turn.
                    let to_turn = (s - (d + PI * lane / 2.0)).abs() - PI * lane / 2.0;
                    v *= (to_turn.max(0.0) / 20.0).clamp(0.3, 1.0);
                }
                s += v * dt;
            }
            sigma
        };
        let mut sigma = simulate(None);
        let mut forward = sigma.last().copied().unwrap_or(0.0);
        if looped {
            let mut d = (forward - PI * lane) / 2.0;
            for _ in 0..4 {
                sigma = simulate(Some(d.max(1.0)));
                let total = sigma.last().copied().unwrap_or(0.0);
                d = ((total - PI * lane) / 2.0).max(1.0);
            }
            forward = d;
        }
        Drive { sigma, forward, looped, lane, fps, height, pitch, wobble }
    }

    /// Centreline arc lengths the camera sees, with room ahead and behind.
    pub fn extent(&self) -> Extent {
        let ahead = 160.0;
        if self.looped {
            Extent { s_min: -ahead, s_max: self.forward + ahead }
        } else {
            Extent { s_min: -60.0, s_max: self.forward + ahead }
        }
    }

    /// Ground position (xy) and driving heading at path length `sigma`, before wander.
    fn ground(&self, line: &Centreline, sigma: f64) -> (Point2<f64>, f64, f64) {
        let wander = 0.25 * (TAU * sigma / self.wobble[4] + self.wobble[0]).sin();
        if !self.looped || sigma <= self.forward {
            let (p, h) = line.at(sigma);
            let left = nalgebra::Vector2::new(-h.sin(), h.cos());
            return (p + left * (-self.lane + wander), h, wander);
        }
        let turn = PI * self.lane;
        if sigma <= self.forward + turn {
            let (c, h) = line.at(self.forward);
            let phi = (sigma - self.forward) / self.lane;
            let left = nalgebra::Vector2::new(-h.sin(), h.cos());
            let t = nalgebra::Vector2::new(h.cos(), h.sin());
            return (c - left * (self.lane * phi.cos()) + t * (self.lane * phi.sin()), h + phi, 0.0);
        }
        let s = self.forward - (sigma - self.forward - turn);
        let (p, h) = line.at(s);
        let left = nalgebra::Vector2::new(-h.sin(), h.cos());
        (p + left * (self.lane + wander), h + PI, wander)
    }

    /// True `cam_from_world` of every frame.
    pub fn poses(&self, line: &Centreline) -> Vec<Pose> {
        self.sigma
            .iter()
            .enumerate()
            .map(|(i, &sigma)| {
                let t = i as f64 / self.fps;
                let (p, _, _) = self.ground(line, sigma);
                // Heading from the path's own tangent, so wander and turns show as yaw.
                let (a, _, _) = self.ground(line, sigma - 0.5);
                let (b, _, _) = self.ground(line, sigma + 0.5);
                let d = b - a;
                let heading = d.y.atan2(d.x) + 0.5f64.to_radians() * (TAU * t / self.wobble[5] + self.wobble[1]).sin();
                let pitch = self.pitch + 0.3f64.to_radians() * (TAU * t / 1.3 + self.wobble[2]).sin();
                let roll = 0.3f64.to_radians() * (TAU * t / 2.1 + self.wobble[3]).sin();
                let z = self.height + 0.01 * (TAU * t / 0.9).sin();
                camera_pose(Vector3::new(p.x, p.y, z), heading, pitch, roll)
            })
            .collect()
    }
}

/// `cam_from_world` of a camera at `centre` looking along `heading` (radians from +x, z up),
/// pitched down by `pitch` and rolled by `roll` (camera axes x right, y down, z forward).
pub fn camera_pose(centre: Vector3<f64>, heading: f64, pitch: f64, roll: f64) -> Pose {
    let (sh, ch) = heading.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let forward = Vector3::new(ch * cp, sh * cp, -sp);
    let right0 = Vector3::new(sh, -ch, 0.0);
    let down0 = forward.cross(&right0);
    let roll_rot = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(forward), roll);
    let right = roll_rot * right0;
    let down = roll_rot * down0;
    // Rows of R = camera axes in world coordinates.
    let r = Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
    let rotation = UnitQuaternion::from_matrix(&r);
    let translation = -(rotation * centre);
    Pose { rotation, translation }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn camera_axes_follow_opencv_convention() {
        let pose = camera_pose(Vector3::new(1.0, 2.0, 1.5), 0.0, 0.0, 0.0);
        // A point 10 m ahead (+x) is straight in front; one above is at negative y.
        let p = pose.transform(&Point3::new(11.0, 2.0, 1.5));
        assert!((p - Point3::new(0.0, 0.0, 10.0)).norm() < 1e-12);
        let p = pose.transform(&Point3::new(11.0, 2.0, 2.5));
        assert!(p.y < 0.0);
        let p = pose.transform(&Point3::new(11.0, 1.0, 1.5));
        assert!(p.x > 0.0, "right of the car (−y) is +x in the image");
        assert!((pose.center().coords - Vector3::new(1.0, 2.0, 1.5)).norm() < 1e-12);
    }

    #[test]
    fn drive_is_smooth_and_loop_returns_home() {
        let d = Drive::new(1, 120, 10.0, false, 2.0);
        for w in d.sigma.windows(2) {
            let step = w[1] - w[0];
            assert!(step > 0.1 && step < 1.3, "{step}");
        }
        let d = Drive::new(1, 200, 10.0, true, 2.0);
        let line = Centreline {
            blocks: vec![super::super::layout::Block {
                origin: Point2::new(-100.0, 0.0),
                heading: 0.0,
                length: 1000.0,
                s0: -100.0,
            }],
            arcs: vec![],
        };
        let poses = d.poses(&line);
        let first = poses[0].center();
        let last = poses[poses.len() - 1].center();
        // Back near the start, on the other lane.
        assert!((last.x - first.x).abs() < 5.0, "{first} {last}");
        assert!((last.y - first.y - 4.0).abs() < 1.0, "{first} {last}");
    }
}
