//! Per-pixel viewing rays (x, y, 1) of a map, computed once per camera and shared by every frame
//! that uses it. Pinhole cameras are separable (x depends on the column only, y on the row only),
//! so they store one row and one column instead of a table.
use crate::error::{Error, Result};
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

#[derive(Debug)]
pub struct Rays {
    pub width: usize,
    pub height: usize,
    grid: Grid,
}

#[derive(Debug)]
enum Grid {
    Separable { xs: Vec<f32>, ys: Vec<f32> },
    Table { x: Vec<f32>, y: Vec<f32> },
}

/// The y part of one row's rays.
#[derive(Clone, Copy)]
pub enum RowY<'a> {
    Const(f32),
    PerPixel(&'a [f32]),
}

impl RowY<'_> {
    #[inline(always)]
    pub fn at(&self, c: usize) -> f32 {
        match self {
            RowY::Const(v) => *v,
            RowY::PerPixel(s) => s[c],
        }
    }
}

impl Rays {
    /// Rays through the pixel centres (c + 0.5, r + 0.5) of a `camera.width`×`camera.height` map.
    pub fn new(camera: &Camera) -> Result<Rays> {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let un = |c: f64, r: f64| -> Result<Vector3<f64>> {
            let v = camera.unproject(&Vector2::new(c, r))?;
            if !(v.z.abs() > 1e-12 && v.x.is_finite() && v.y.is_finite()) {
                return Err(Error::Invalid(format!("camera {}: pixel ({c}, {r}) has no viewing ray", camera.id)));
            }
            Ok(v / v.z)
        };
        let grid = if matches!(camera.model, CameraModel::Pinhole | CameraModel::SimplePinhole) {
            let mut xs = Vec::with_capacity(w);
            for c in 0..w {
                xs.push(un(c as f64 + 0.5, 0.5)?.x as f32);
            }
            let mut ys = Vec::with_capacity(h);
            for r in 0..h {
                ys.push(un(0.5, r as f64 + 0.5)?.y as f32);
            }
            Grid::Separable { xs, ys }
        } else {
            let mut x = Vec::with_capacity(w * h);
            let mut y = Vec::with_capacity(w * h);
            for r in 0..h {
                for c in 0..w {
                    let v = un(c as f64 + 0.5, r as f64 + 0.5)?;
                    x.push(v.x as f32);
                    y.push(v.y as f32);
                }
            }
            Grid::Table { x, y }
        };
        Ok(Rays { width: w, height: h, grid })
    }

    /// (x of every column, y of the row) for row `r`.
    #[inline]
    pub fn row(&self, r: usize) -> (&[f32], RowY<'_>) {
        match &self.grid {
            Grid::Separable { xs, ys } => (xs, RowY::Const(ys[r])),
            Grid::Table { x, y } => {
                let a = r * self.width;
                (&x[a..a + self.width], RowY::PerPixel(&y[a..a + self.width]))
            }
        }
    }

    #[inline]
    pub fn ray(&self, r: usize, c: usize) -> Vector3<f64> {
        let (xs, ys) = self.row(r);
        Vector3::new(xs[c] as f64, ys.at(c) as f64, 1.0)
    }
}

/// Rays shared between frames with the same camera and map size.
#[derive(Default)]
pub struct RayCache {
    map: Mutex<HashMap<Vec<u64>, Arc<Rays>>>,
}

impl RayCache {
    pub fn get(&self, camera: &Camera) -> Result<Arc<Rays>> {
        let mut key = vec![camera.model as u64, camera.width, camera.height];
        key.extend(camera.params.iter().map(|p| p.to_bits()));
        if let Some(r) = self.map.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok(r);
        }
        let rays = Arc::new(Rays::new(camera)?);
        if let Ok(mut m) = self.map.lock() {
            m.insert(key, rays.clone());
        }
        Ok(rays)
    }
}
