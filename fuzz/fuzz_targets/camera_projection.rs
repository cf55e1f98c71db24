//! Camera models with arbitrary parameters and inputs: project/unproject return a value or an
//! error, never panic (a round trip is not asserted: arbitrary distortion may fold).
#![no_main]
use libfuzzer_sys::fuzz_target;
use planeforge_colmap::{Camera, CameraModel};

fuzz_target!(|data: &[u8]| {
    let Some((&id, rest)) = data.split_first() else { return };
    let Some(model) = CameraModel::from_id(i32::from(id % 19)) else { return };
    let values: Vec<f64> = rest.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect();
    let n = model.num_params();
    if values.len() < n + 3 {
        return;
    }
    let cam = Camera { id: 1, model, width: 640, height: 480, params: values[..n].to_vec() };
    let x = nalgebra::Vector3::new(values[n], values[n + 1], values[n + 2]);
    if let Ok(px) = cam.project(&x) {
        let _ = cam.unproject(&px);
    }
    let _ = cam.unproject(&nalgebra::Vector2::new(values[n], values[n + 1]));
    let _ = cam.focal_principal();
    let _ = cam.scaled_to(320, 240);
});
