//! `planeforge view`: a Rerun recording of the project (cargo feature `rerun`).
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Propagated project folder.
    pub project: PathBuf,
    /// Write the recording to this .rrd file.
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// Open the Rerun viewer (must be installed: `rerun` on PATH).
    #[arg(long)]
    pub spawn: bool,
    /// Log every N-th frame.
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Override a project setting while opening it, e.g. `--set workspace.depth=photometric`
    /// (repeatable; the keys of planeforge.toml, values in TOML syntax).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
}

#[cfg(not(feature = "rerun"))]
pub fn run(_a: Args) -> anyhow::Result<()> {
    anyhow::bail!(
        "this planeforge was built without Rerun support; rebuild with `cargo build --release -p planeforge --features rerun` \
         (a large dependency: about 400 crates and several minutes), or use `planeforge preview` / `planeforge mesh`"
    )
}

/// Logs, per frame on the `frame` timeline: the camera (`world/camera`: pose as Transform3D,
/// Pinhole), its image, metric depth and plane segmentation (`world/camera/image/...`, with an
/// annotation context mapping each global plane id to its colour and class); statically, every
/// plane patch as a Mesh3D (`world/planes/<id>`). World units are metres, camera axes RDF.
#[cfg(feature = "rerun")]
pub fn run(a: Args) -> anyhow::Result<()> {
    use anyhow::Context;
    use planeforge_core::export::colour::plane_colour;
    use planeforge_core::export::mesh::{self, MeshOptions};
    use planeforge_core::export::project::Propagated;
    use planeforge_core::export::NoProgress;

    if a.save.is_none() && !a.spawn {
        anyhow::bail!("pass --save run.rrd or --spawn");
    }
    let mut overrides = planeforge_core::project::Overrides::none();
    overrides.assign_all(&a.set).context("--set")?;
    let p = Propagated::open(&a.project, &overrides, true).with_context(|| format!("open {}", a.project.display()))?;
    let builder = rerun::RecordingStreamBuilder::new("planeforge");
    let rec = match (&a.save, a.spawn) {
        (Some(path), _) => builder.save(path)?,
        (None, _) => builder.spawn()?,
    };
    rec.log_static("world", &rerun::ViewCoordinates::RDF())?;
    // Annotation context: segmentation pixels hold the global plane id + 1 (0 = non-planar).
    let mut classes: std::collections::BTreeMap<u32, String> = std::collections::BTreeMap::new();
    for f in &p.frames {
        for l in &f.planes.labels {
            classes.entry(l.plane_id).or_insert_with(|| l.class.clone().unwrap_or_else(|| "plane".into()));
        }
    }
    let mut infos: Vec<(u16, String, rerun::Rgba32)> = vec![(0, "non-planar".into(), rerun::Rgba32::from_rgb(0, 0, 0))];
    for (id, class) in &classes {
        let c = plane_colour(*id);
        infos.push((
            (*id + 1).min(u16::MAX as u32) as u16,
            format!("{class} {id}"),
            rerun::Rgba32::from_rgb(c[0], c[1], c[2]),
        ));
    }
    let infos: Vec<(u16, &str, rerun::Rgba32)> = infos.iter().map(|(i, s, c)| (*i, s.as_str(), *c)).collect();
    rec.log_static("world/camera/image/segmentation", &rerun::AnnotationContext::new(infos))?;
    let (m, _) = mesh::build(&p, &MeshOptions { frusta: false, ..MeshOptions::default() }, &NoProgress)?;
    let mut by_plane: std::collections::BTreeMap<i32, Vec<[u32; 3]>> = std::collections::BTreeMap::new();
    for f in &m.faces {
        by_plane.entry(f.plane_id).or_default().push(f.v);
    }
    for (id, tris) in by_plane {
        let mesh3d = rerun::Mesh3D::new(m.vertices.iter().copied())
            .with_vertex_colors(m.colours.iter().map(|c| rerun::Rgba32::from_rgb(c[0], c[1], c[2])))
            .with_triangle_indices(tris.into_iter().map(rerun::TriangleIndices::from));
        rec.log_static(format!("world/planes/{id}"), &mesh3d)?;
    }
    for f in p.frames.iter().step_by(a.every.max(1)) {
        rec.set_time_sequence("frame", f.index as i64);
        let cam = p.camera(f);
        let (fx, fy, cx, cy) = cam.focal_principal()?;
        let world_from_cam = p.pose_metres(f).inverse();
        let q = world_from_cam.rotation.quaternion();
        let t = world_from_cam.translation;
        rec.log(
            "world/camera",
            &rerun::Transform3D::from_translation_rotation(
                [t.x as f32, t.y as f32, t.z as f32],
                rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
            ),
        )?;
        let (w, h) = (cam.width as u32, cam.height as u32);
        rec.log(
            "world/camera/image",
            &rerun::Pinhole::from_focal_length_and_resolution([fx as f32, fy as f32], [w as f32, h as f32])
                .with_principal_point([cx as f32, cy as f32]),
        )?;
        let img = p.image(f)?;
        rec.log("world/camera/image/rgb", &rerun::Image::from_rgb24(img.into_raw(), [w, h]))?;
        if let Some(d) = p.depth_metres(f)? {
            let bytes: Vec<u8> = d.0.data.iter().flat_map(|v| v.to_le_bytes()).collect();
            let format = rerun::ImageFormat::depth([d.width() as u32, d.height() as u32], rerun::ChannelDatatype::F32);
            rec.log("world/camera/image/depth", &rerun::DepthImage::new(bytes, format).with_meter(1.0))?;
        }
        let labels = p.labels(f)?;
        let mut ids = [0u16; 256];
        for l in &f.planes.labels {
            ids[l.label as usize] = (l.plane_id + 1).min(u16::MAX as u32) as u16;
        }
        let seg: Vec<u8> = labels.as_raw().iter().flat_map(|&v| ids[v as usize].to_le_bytes()).collect();
        let format = rerun::ImageFormat::segmentation([labels.width(), labels.height()], rerun::ChannelDatatype::U16);
        rec.log("world/camera/image/segmentation", &rerun::SegmentationImage::new(seg, format))?;
    }
    rec.flush_blocking().map_err(|e| anyhow::anyhow!("flushing the Rerun recording: {e}"))?;
    match &a.save {
        Some(path) => {
            println!("wrote {} ({} frames); open it with `rerun {}`", path.display(), p.frames.len(), path.display())
        }
        None => println!("sent {} frames to the Rerun viewer", p.frames.len()),
    }
    Ok(())
}
