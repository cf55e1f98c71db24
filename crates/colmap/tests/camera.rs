//! Camera models 0-10: projection and unprojection against COLMAP's own values, round trips at
//! grid and edge pixels, and the model table.
//!
//! Golden values come from COLMAP's implementation (pycolmap 4.2.1, `Camera.img_from_cam` and
//! `Camera.cam_from_img`) for a 640×480 camera with the parameters below; one of them is checked
//! by hand in `simple_radial_by_hand`.
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel, Error};

fn params(id: i32) -> Vec<f64> {
    match id {
        0 => vec![500.0, 320.0, 240.0],
        1 => vec![500.0, 510.0, 320.0, 240.0],
        2 => vec![500.0, 320.0, 240.0, -0.05],
        3 => vec![500.0, 320.0, 240.0, -0.1, 0.02],
        4 => vec![500.0, 510.0, 320.0, 240.0, -0.1, 0.02, 0.001, -0.0005],
        5 => vec![300.0, 305.0, 320.0, 240.0, 0.05, -0.01, 0.002, -0.0005],
        6 => vec![500.0, 510.0, 320.0, 240.0, -0.1, 0.02, 0.001, -0.0005, 0.001, 0.05, 0.01, 0.001],
        7 => vec![300.0, 305.0, 320.0, 240.0, 0.9],
        8 => vec![300.0, 320.0, 240.0, 0.05],
        9 => vec![300.0, 320.0, 240.0, 0.05, -0.01],
        10 => vec![300.0, 305.0, 320.0, 240.0, 0.05, -0.01, 0.001, -0.0005, 0.002, -0.0005, 0.0005, -0.0003],
        _ => unreachable!(),
    }
}

fn camera(id: i32) -> Camera {
    let model = CameraModel::from_id(id).unwrap();
    Camera { id: 1, model, width: 640, height: 480, params: params(id) }
}

const POINTS: [[f64; 3]; 3] = [[0.3, -0.2, 2.0], [-1.1, 0.7, 1.5], [0.0, 0.0, 1.0]];

/// img_from_cam(POINTS) per model.
const PROJECTED: [[[f64; 2]; 2]; 11] = [
    [[395.0, 190.0], [-46.666666666666686, 473.33333333333337]],
    [[395.0, 189.0], [-46.666666666666686, 478.0]],
    [[394.878125, 190.08125], [-32.81481481481484, 464.5185185185185]],
    [[394.757834375, 190.16144375], [-23.14930041152263, 458.36773662551434]],
    [[394.723459375, 189.199097625], [-23.949300411522643, 463.5170913580247]],
    [[364.59216167653733, 209.77642375256914], [134.69114538021842, 359.8892135191617]],
    [[394.6013879324923, 189.28210620590522], [-9.664466988434413, 454.2449358452201]],
    [[367.82576743849194, 207.58475762502215], [123.56062958339021, 367.09031995135206]],
    [[364.59260942061815, 210.27159371958788], [134.25876084178051, 358.1989703734124]],
    [[364.592158832433, 210.27189411171136], [134.7335407372637, 357.8968377126503]],
    [[364.576744644183, 209.79366513375206], [134.4426683980922, 360.1592854099164]],
];

const PIXELS: [[f64; 2]; 4] = [[10.5, 470.5], [600.0, 30.0], [0.0, 0.0], [640.0, 480.0]];

/// cam_from_img(PIXELS) per model (x, y of the ray with z = 1).
const UNPROJECTED: [[[f64; 2]; 4]; 11] = [
    [[-0.619, 0.461], [0.56, -0.42], [-0.64, -0.48], [0.64, 0.48]],
    [
        [-0.619, 0.4519607843137255],
        [0.56, -0.4117647058823529],
        [-0.64, -0.47058823529411764],
        [0.64, 0.47058823529411764],
    ],
    [
        [-0.6393114346602262, 0.47612693275987766],
        [0.5748398915336508, -0.43112991865023803],
        [-0.6627416997969521, -0.49705627484771403],
        [0.6627416997969521, 0.49705627484771403],
    ],
    [
        [-0.6572034040317949, 0.4894519697231946],
        [0.588384240923221, -0.4412881806924156],
        [-0.6824318505727556, -0.5118238879295667],
        [0.6824318505727556, 0.5118238879295667],
    ],
    [
        [-0.6550127353623716, 0.477813478858826],
        [0.5892952537297887, -0.43366139051937763],
        [-0.6817372350790405, -0.5023226532449196],
        [0.6819487098815371, 0.5003908469453766],
    ],
    [
        [-2.146056927297606, 1.5720737998636556],
        [1.6045211673219069, -1.1836631562210786],
        [-2.440159018158846, -1.800117308477837],
        [2.440159018158846, 1.800117308477837],
    ],
    [
        [-0.6850134621272872, 0.49965487407996423],
        [0.610148425375276, -0.4490337600930967],
        [-0.7170976740963447, -0.5284944702959328],
        [0.7172199199952299, 0.526155627521018],
    ],
    [
        [-1.870695006692786, 1.3703600170852634],
        [1.4315812217413484, -1.0560845078419783],
        [-2.0985864296587016, -1.5481375300760913],
        [2.0985864296587016, 1.5481375300760913],
    ],
    [
        [-2.0626103745237008, 1.5361282433851793],
        [1.5721917359126003, -1.1791438019344502],
        [-2.317287527165149, -1.737965645373862],
        [2.317287527165149, 1.737965645373862],
    ],
    [
        [-2.2075360870429077, 1.6440616092516644],
        [1.6303832650743204, -1.2227874488057402],
        [-2.530195159538257, -1.897646369653693],
        [2.530195159538257, 1.897646369653693],
    ],
    [
        [-2.1271139285152136, 1.5560906492581181],
        [1.6144049093933097, -1.19244238662035],
        [-2.4480319760031644, -1.808448877811845],
        [2.4324016106118918, 1.7918958799453693],
    ],
];

#[test]
fn model_table() {
    let names = [
        "SIMPLE_PINHOLE",
        "PINHOLE",
        "SIMPLE_RADIAL",
        "RADIAL",
        "OPENCV",
        "OPENCV_FISHEYE",
        "FULL_OPENCV",
        "FOV",
        "SIMPLE_RADIAL_FISHEYE",
        "RADIAL_FISHEYE",
        "THIN_PRISM_FISHEYE",
        "RAD_TAN_THIN_PRISM_FISHEYE",
        "SIMPLE_DIVISION",
        "DIVISION",
        "SIMPLE_FISHEYE",
        "FISHEYE",
        "EUCM",
        "EQUIRECTANGULAR",
    ];
    let counts = [3, 4, 4, 5, 8, 8, 12, 5, 4, 5, 12, 16, 4, 5, 3, 4, 6, 2];
    for (id, (name, n)) in names.iter().zip(counts).enumerate() {
        let m = CameraModel::from_id(id as i32).unwrap();
        assert_eq!(m.id(), id as i32);
        assert_eq!(m.name(), *name);
        assert_eq!(m.num_params(), n, "{name}");
        assert_eq!(CameraModel::from_name(name), Some(m));
    }
    assert_eq!(CameraModel::from_id(18), None);
    assert_eq!(CameraModel::from_id(-1), None);
    assert_eq!(CameraModel::from_name("pinhole"), None);
}

#[test]
fn simple_radial_by_hand() {
    // u = 0.15, v = -0.1, r² = 0.0325, factor 1 − 0.05·0.0325 = 0.998375.
    let px = camera(2).project(&Vector3::new(0.3, -0.2, 2.0)).unwrap();
    assert!((px.x - (500.0 * 0.15 * 0.998375 + 320.0)).abs() < 1e-12);
    assert!((px.y - (500.0 * -0.1 * 0.998375 + 240.0)).abs() < 1e-12);
}

#[test]
fn projection_matches_colmap() {
    for id in 0..=10 {
        let cam = camera(id);
        for (p, want) in POINTS.iter().zip(PROJECTED[id as usize]) {
            let px = cam.project(&Vector3::from(*p)).unwrap();
            let err = (px - Vector2::from(want)).norm();
            assert!(err < 1e-9, "{}: {p:?} → {px:?}, COLMAP {want:?}", cam.model);
        }
        // The optical axis lands on the principal point for every model.
        let c = cam.project(&Vector3::from(POINTS[2])).unwrap();
        assert!((c - Vector2::new(320.0, 240.0)).norm() < 1e-12, "{}", cam.model);
    }
}

#[test]
fn unprojection_matches_colmap() {
    for id in 0..=10 {
        let cam = camera(id);
        for (px, want) in PIXELS.iter().zip(UNPROJECTED[id as usize]) {
            let ray = cam.unproject(&Vector2::from(*px)).unwrap();
            assert_eq!(ray.z, 1.0);
            let err = (ray.xy() - Vector2::from(want)).norm();
            // COLMAP stops when its step is below 1e-5; its answers are good to about 1e-9.
            assert!(err < 1e-8, "{}: {px:?} → {ray:?}, COLMAP {want:?} (diff {err:e})", cam.model);
        }
    }
}

#[test]
fn round_trip_at_grid_and_edge_pixels() {
    for id in 0..=10 {
        let cam = camera(id);
        let mut worst = 0.0f64;
        for i in 0..=16 {
            for j in 0..=12 {
                let px = Vector2::new(640.0 * i as f64 / 16.0, 480.0 * j as f64 / 12.0);
                let ray = cam.unproject(&px).unwrap_or_else(|e| panic!("{}: {px:?}: {e}", cam.model));
                for depth in [0.5, 7.0] {
                    let back = cam.project(&(ray * depth)).unwrap();
                    worst = worst.max((back - px).norm());
                }
            }
        }
        assert!(worst < 1e-6, "{}: worst round trip {worst:e} px", cam.model);
    }
}

#[test]
fn round_trip_from_points() {
    for id in 0..=10 {
        let cam = camera(id);
        for x in [-0.5, -0.2, 0.0, 0.1, 0.4] {
            for y in [-0.4, 0.0, 0.3] {
                let p = Vector3::new(x, y, 1.0) * 3.0;
                let px = cam.project(&p).unwrap();
                let ray = cam.unproject(&px).unwrap();
                let err = (ray * 3.0 - p).norm();
                assert!(err < 1e-9, "{}: {p:?} → {px:?} → {ray:?}", cam.model);
            }
        }
    }
}

#[test]
fn fov_with_tiny_omega_is_continuous() {
    let mut cam = camera(7);
    let p = Vector3::new(0.3, -0.2, 1.0);
    cam.params[4] = 1e-9;
    let tiny = cam.project(&p).unwrap();
    cam.params[4] = 1e-5;
    let small = cam.project(&p).unwrap();
    // The factor differs from 1 by about ω²(1/12 − r²/3), i.e. < 1e-10 px here.
    assert!((tiny - Vector2::new(300.0 * 0.3 + 320.0, 305.0 * -0.2 + 240.0)).norm() < 1e-9);
    assert!((tiny - small).norm() < 1e-6);
    let ray = cam.unproject(&small).unwrap();
    assert!((ray - p).norm() < 1e-12);
}

#[test]
fn points_behind_the_camera_are_rejected() {
    let cam = camera(1);
    assert!(cam.project(&Vector3::new(0.1, 0.1, -1.0)).is_err());
    assert!(cam.project(&Vector3::new(0.1, 0.1, 0.0)).is_err());
    assert!(cam.project(&Vector3::new(f64::NAN, 0.1, 1.0)).is_err());
    assert!(cam.unproject(&Vector2::new(f64::INFINITY, 0.0)).is_err());
}

#[test]
fn fisheye_beyond_hemisphere_is_an_error() {
    // θ = |(x − cx)/f| ≥ π/2 has no forward ray.
    let cam = Camera {
        id: 1,
        model: CameraModel::OpenCvFisheye,
        width: 640,
        height: 480,
        params: vec![100.0, 100.0, 320.0, 240.0, 0.0, 0.0, 0.0, 0.0],
    };
    assert!(cam.unproject(&Vector2::new(320.0 + 100.0 * 1.6, 240.0)).is_err());
    assert!(cam.unproject(&Vector2::new(320.0 + 100.0 * 1.5, 240.0)).is_ok());
}

#[test]
fn newer_models_load_but_do_not_project() {
    for id in 11..=17 {
        let model = CameraModel::from_id(id).unwrap();
        let cam = Camera { id: 3, model, width: 10, height: 10, params: vec![1.0; model.num_params()] };
        let err = cam.project(&Vector3::new(0.0, 0.0, 1.0)).unwrap_err();
        assert!(matches!(err, Error::UnsupportedModel(_)));
        assert_eq!(err.to_string(), format!("camera model {} is not supported for projection", model.name()));
        let err = cam.unproject(&Vector2::new(1.0, 1.0)).unwrap_err();
        assert!(matches!(err, Error::UnsupportedModel(_)));
    }
}

#[test]
fn wrong_parameter_count_is_an_error() {
    let mut cam = camera(4);
    cam.params.pop();
    let err = cam.project(&Vector3::new(0.0, 0.0, 1.0)).unwrap_err().to_string();
    assert!(err.contains("needs 8 parameters, has 7"), "{err}");
    assert!(cam.focal_principal().is_err());
}

#[test]
fn focal_principal_per_model() {
    assert_eq!(camera(0).focal_principal().unwrap(), (500.0, 500.0, 320.0, 240.0));
    assert_eq!(camera(4).focal_principal().unwrap(), (500.0, 510.0, 320.0, 240.0));
    assert_eq!(camera(9).focal_principal().unwrap(), (300.0, 300.0, 320.0, 240.0));
    let eucm =
        Camera { id: 1, model: CameraModel::Eucm, width: 8, height: 8, params: vec![7.0, 6.0, 4.0, 3.0, 0.5, 1.0] };
    assert_eq!(eucm.focal_principal().unwrap(), (7.0, 6.0, 4.0, 3.0));
    let equi = Camera { id: 1, model: CameraModel::Equirectangular, width: 8, height: 4, params: vec![8.0, 4.0] };
    assert!(equi.focal_principal().is_err());
}

#[test]
fn scaled_intrinsics_for_smaller_dense_maps() {
    // PandaSet-like camera, map written with max_image_size 1000 → 1000×563 (rounded).
    let cam = Camera {
        id: 1,
        model: CameraModel::Pinhole,
        width: 1920,
        height: 1080,
        params: vec![1970.0, 1971.0, 970.0, 483.0],
    };
    let small = cam.scaled_to(1000, 563);
    assert_eq!((small.width, small.height), (1000, 563));
    let (sx, sy) = (1000.0 / 1920.0, 563.0 / 1080.0);
    let want = [1970.0 * sx, 1971.0 * sy, 970.0 * sx, 483.0 * sy];
    for (a, b) in small.params.iter().zip(want) {
        assert!((a - b).abs() < 1e-9);
    }
    // The same scene point lands at the scaled position in the small map.
    let x = Vector3::new(1.3, -0.4, 9.0);
    let big = cam.project(&x).unwrap();
    let px = small.project(&x).unwrap();
    assert!((px.x - big.x * sx).abs() < 1e-9 && (px.y - big.y * sy).abs() < 1e-9);
    // Distortion coefficients are unchanged; a single focal length takes the mean factor.
    let r = camera(3).scaled_to(320, 240);
    assert_eq!(r.params, vec![250.0, 160.0, 120.0, -0.1, 0.02]);
    let half = Camera {
        id: 1,
        model: CameraModel::SimpleRadial,
        width: 100,
        height: 100,
        params: vec![100.0, 50.0, 50.0, 0.1],
    };
    let s = half.scaled_to(50, 100);
    assert_eq!(s.params, vec![75.0, 25.0, 50.0, 0.1]);
}

#[test]
fn pixels_beyond_the_distortion_fold_are_errors() {
    // r(1 − 0.5 r²) peaks at 0.544 (r = 0.816): a distorted radius of 0.7 has no preimage.
    let cam = Camera {
        id: 4,
        model: CameraModel::SimpleRadial,
        width: 200,
        height: 200,
        params: vec![100.0, 100.0, 100.0, -0.5],
    };
    let e = cam.unproject(&Vector2::new(170.0, 100.0)).unwrap_err().to_string();
    assert!(e.contains("outside the valid domain of camera 4"), "{e}");
    let ray = cam.unproject(&Vector2::new(150.0, 100.0)).unwrap();
    assert!((cam.project(&ray).unwrap() - Vector2::new(150.0, 100.0)).norm() < 1e-6);
}
