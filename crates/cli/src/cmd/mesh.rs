//! `planeforge mesh`: the global planes as coloured patches plus camera frusta, binary PLY.
use super::export::BarProgress;
use anyhow::Context;
use planeforge_core::export::mesh::{self, Extent, MeshOptions};
use planeforge_core::export::project::Propagated;
use planeforge_core::export::render::{self, View};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Propagated project folder.
    pub project: PathBuf,
    /// Output PLY file (binary little-endian; opens in MeshLab).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Plane extent: cells (the labelled area with its holes) or hull (convex hull).
    #[arg(long, default_value = "cells")]
    pub extent: Extent,
    /// Cell size on the plane, metres (extent cells).
    #[arg(long, default_value_t = 0.25)]
    pub cell: f64,
    /// Pixels farther than this are not lifted onto their plane, metres.
    #[arg(long, default_value_t = 40.0)]
    pub max_depth: f64,
    /// Lift every N-th pixel in x and y.
    #[arg(long, default_value_t = 2)]
    pub stride: usize,
    /// Leave out the camera frusta.
    #[arg(long)]
    pub no_frusta: bool,
    /// Also render the mesh seen from behind and above the first camera to this PNG.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// Replace an existing output file.
    #[arg(long)]
    pub overwrite: bool,
    /// Override a project setting while opening it, e.g. `--set workspace.depth=photometric`
    /// (repeatable; the keys of planeforge.toml, values in TOML syntax).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.out.exists() && !a.overwrite {
        anyhow::bail!("{} exists; pass --overwrite to replace it", a.out.display());
    }
    let mut overrides = planeforge_core::project::Overrides::none();
    overrides.assign_all(&a.set).context("--set")?;
    let p = Propagated::open(&a.project, &overrides, true).with_context(|| format!("open {}", a.project.display()))?;
    let opts = MeshOptions {
        extent: a.extent,
        cell_m: a.cell,
        max_depth_m: a.max_depth,
        stride: a.stride,
        frusta: !a.no_frusta,
        ..MeshOptions::default()
    };
    let (m, report) = mesh::build(&p, &opts, &BarProgress::default())?;
    let comment = format!("planeforge planes of {}", a.project.display());
    planeforge_core::atomic::write_atomic(&a.out, &m.to_ply(&comment))?;
    println!(
        "{}: {} plane patches, {} camera frusta, {} vertices, {} triangles",
        a.out.display(),
        report.planes.len(),
        report.cameras,
        report.vertices,
        report.faces
    );
    for pl in &report.planes {
        println!(
            "  plane {:>4} {:<10} seen in {:>4} frames  {:>9.1} m²  {:>7} triangles",
            pl.plane_id,
            pl.class.as_deref().unwrap_or("-"),
            pl.frames,
            pl.area_m2,
            pl.triangles
        );
    }
    if let Some(png) = &a.render {
        let first = &p.frames[0];
        let r = p.pose_metres(first).rotation_matrix();
        // Camera axes in the world: rows of R; y points down in the image, so up is −row 1.
        let forward = r.row(2).transpose();
        let up = -r.row(1).transpose();
        let view = View::behind(&m, forward, up, 1200, 800).context("the mesh has no plane patch to render")?;
        let img = render::render(&m, &view);
        let mut bytes = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
        planeforge_core::atomic::write_atomic(png, &bytes)?;
        println!("rendered {}", png.display());
    }
    Ok(())
}
