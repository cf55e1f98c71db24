//! PlaneRecover's plane network (`net.py::plane_pred_net`, spec planerecover.md §2), NCHW.
//!
//! An encoder of five stride-2 stages, a plane-parameter branch from the deepest features and a
//! decoder with skip connections that emits segmentation logits at four scales. Layer names
//! follow the original so checkpoints can be compared by name.
//!
//! Deviations from the TF1 release, all shape-preserving:
//! - "SAME" convolutions use symmetric padding k/2 (TF pads the extra pixel at the bottom/right
//!   for even inputs); transposed 3×3 stride-2 convolutions use padding 1 + output padding 1.
//!   Output sizes are identical; alignment moves by at most one pixel at stride 2.
//! - Bilinear upsampling of the side outputs uses half-pixel centres (`align_corners = false`),
//!   which is what TF1's `resize_bilinear` does only approximately (it has no half-pixel
//!   offset); at an exact factor of 2 the two differ by a quarter pixel.
use crate::conv::{conv2d, conv_transpose2d};
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::PaddingConfig2d;
use burn::tensor::activation::relu;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Distribution, Tensor, TensorData};

/// Planes per image (m); the segmentation has m + 1 channels, the last one non-planar.
pub const NUM_PLANES: usize = 5;
/// Segmentation channels (m + 1).
pub const SEG_CHANNELS: usize = NUM_PLANES + 1;
/// Input must be a multiple of this in both dimensions (five stride-2 stages + skips).
pub const SIZE_MULTIPLE: usize = 32;
/// PlaneRecover's scale of the averaged plane parameters (`param_final` × 0.01).
pub const PLANE_SCALE: f64 = 0.01;

/// Network shape. `width` multiplies every hidden channel count (1.0 = the published network,
/// ≈ 12.74 M parameters); heads keep their sizes. `plane_scale` multiplies the plane head's
/// output (PlaneRecover: 0.01).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NetConfig {
    pub width: f64,
    pub plane_scale: f64,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig { width: 1.0, plane_scale: PLANE_SCALE }
    }
}

impl NetConfig {
    pub fn new(width: f64) -> NetConfig {
        NetConfig { width, ..NetConfig::default() }
    }

    pub fn with_plane_scale(self, plane_scale: f64) -> NetConfig {
        NetConfig { plane_scale, ..self }
    }

    /// A hidden channel count scaled by `width`, at least 2.
    fn ch(&self, c: usize) -> usize {
        ((c as f64 * self.width).round() as usize).max(2)
    }

    pub fn init(&self, device: &Device) -> PlaneNet {
        let c = |n| self.ch(n);
        let k = SEG_CHANNELS;
        PlaneNet {
            cnv1: conv(3, c(32), 7, 2, device),
            cnv1b: conv(c(32), c(32), 7, 1, device),
            cnv2: conv(c(32), c(64), 5, 2, device),
            cnv2b: conv(c(64), c(64), 5, 1, device),
            cnv3: conv(c(64), c(128), 3, 2, device),
            cnv3b: conv(c(128), c(128), 3, 1, device),
            cnv4: conv(c(128), c(256), 3, 2, device),
            cnv4b: conv(c(256), c(256), 3, 1, device),
            cnv5: conv(c(256), c(512), 3, 2, device),
            cnv5b: conv(c(512), c(512), 3, 1, device),
            cnv6_plane: conv(c(512), c(512), 3, 2, device),
            cnv7_plane: conv(c(512), c(512), 3, 2, device),
            param: conv(c(512), 3 * NUM_PLANES, 1, 1, device),
            upcnv5: deconv(c(512), c(256), device),
            icnv5: conv(c(256) + c(256), c(256), 3, 1, device),
            upcnv4: deconv(c(256), c(128), device),
            icnv4: conv(c(128) + c(128), c(128), 3, 1, device),
            disp4: conv(c(128), k, 3, 1, device),
            upcnv3: deconv(c(128), c(64), device),
            icnv3: conv(c(64) + c(64) + k, c(64), 3, 1, device),
            disp3: conv(c(64), k, 3, 1, device),
            upcnv2: deconv(c(64), c(32), device),
            icnv2: conv(c(32) + c(32) + k, c(32), 3, 1, device),
            disp2: conv(c(32), k, 3, 1, device),
            upcnv1: deconv(c(32), c(16), device),
            icnv1: conv(c(16) + k, c(16), 3, 1, device),
            disp1: conv(c(16), k, 3, 1, device),
            plane_scale: self.plane_scale,
        }
    }
}

#[derive(Module, Debug)]
pub struct PlaneNet {
    cnv1: Conv2d,
    cnv1b: Conv2d,
    cnv2: Conv2d,
    cnv2b: Conv2d,
    cnv3: Conv2d,
    cnv3b: Conv2d,
    cnv4: Conv2d,
    cnv4b: Conv2d,
    cnv5: Conv2d,
    cnv5b: Conv2d,
    cnv6_plane: Conv2d,
    cnv7_plane: Conv2d,
    param: Conv2d,
    upcnv5: ConvTranspose2d,
    icnv5: Conv2d,
    upcnv4: ConvTranspose2d,
    icnv4: Conv2d,
    disp4: Conv2d,
    upcnv3: ConvTranspose2d,
    icnv3: Conv2d,
    disp3: Conv2d,
    upcnv2: ConvTranspose2d,
    icnv2: Conv2d,
    disp2: Conv2d,
    upcnv1: ConvTranspose2d,
    icnv1: Conv2d,
    disp1: Conv2d,
    #[module(skip)]
    plane_scale: f64,
}

/// What the network returns for a batch.
#[derive(Clone, Debug)]
pub struct NetOutput {
    /// [B, m, 3] plane parameters p = n/d (camera frame, pᵀQ = 1 on the plane).
    pub planes: Tensor<3>,
    /// Segmentation logits [B, m+1, H/2^s, W/2^s] for s = 0..3 (full resolution first).
    pub logits: [Tensor<4>; 4],
}

impl PlaneNet {
    /// `image`: [B, 3, H, W] in [−1, 1], H and W multiples of [`SIZE_MULTIPLE`].
    pub fn forward(&self, image: Tensor<4>) -> NetOutput {
        let r = |c: &Conv2d, x: Tensor<4>| relu(conv2d(c, x));
        let rd = |c: &ConvTranspose2d, x: Tensor<4>| relu(conv_transpose2d(c, x));

        let cnv1b = r(&self.cnv1b, r(&self.cnv1, image));
        let cnv2b = r(&self.cnv2b, r(&self.cnv2, cnv1b.clone()));
        let cnv3b = r(&self.cnv3b, r(&self.cnv3, cnv2b.clone()));
        let cnv4b = r(&self.cnv4b, r(&self.cnv4, cnv3b.clone()));
        let cnv5b = r(&self.cnv5b, r(&self.cnv5, cnv4b.clone()));

        // Plane branch: two more stride-2 stages, 1×1 to 3m, spatial mean, × plane_scale.
        let plane = r(&self.cnv7_plane, r(&self.cnv6_plane, cnv5b.clone()));
        let param = conv2d(&self.param, plane);
        let [b, _, _, _] = param.dims();
        let planes = param.mean_dims(&[2, 3]).reshape([b, NUM_PLANES, 3]).mul_scalar(self.plane_scale);

        // Mask branch.
        let up5 = rd(&self.upcnv5, cnv5b);
        let i5 = r(&self.icnv5, Tensor::cat(vec![up5, cnv4b], 1));
        let up4 = rd(&self.upcnv4, i5);
        let i4 = r(&self.icnv4, Tensor::cat(vec![up4, cnv3b], 1));
        let disp4 = conv2d(&self.disp4, i4.clone());

        let up3 = rd(&self.upcnv3, i4);
        let i3 = r(&self.icnv3, Tensor::cat(vec![up3, cnv2b, upsample2(disp4.clone())], 1));
        let disp3 = conv2d(&self.disp3, i3.clone());

        let up2 = rd(&self.upcnv2, i3);
        let i2 = r(&self.icnv2, Tensor::cat(vec![up2, cnv1b, upsample2(disp3.clone())], 1));
        let disp2 = conv2d(&self.disp2, i2.clone());

        let up1 = rd(&self.upcnv1, i2);
        let i1 = r(&self.icnv1, Tensor::cat(vec![up1, upsample2(disp2.clone())], 1));
        let disp1 = conv2d(&self.disp1, i1);

        NetOutput { planes, logits: [disp1, disp2, disp3, disp4] }
    }
}

/// Axis-aligned planes of a forward-looking street camera (camera frame: x right, y down, z
/// forward; p = n/d with pᵀX = 1): the ground 1.5 m below, walls 5 m to the left and right, a
/// plane 3 m above and a frontal plane 20 m ahead.
pub const STREET_PRIOR: [[f32; 3]; NUM_PLANES] =
    [[0.0, 1.0 / 1.5, 0.0], [-0.2, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, -1.0 / 3.0, 0.0], [0.0, 0.0, 0.05]];

impl PlaneNet {
    /// Sets the plane head's bias so that, before training, plane k is `planes[k]`.
    ///
    /// Not in PlaneRecover (zero bias): with all five planes starting at p ≈ 0 every plane fits
    /// every pixel equally badly, and in a short run the first plane to fit the ground takes every
    /// planar pixel while the others never receive gradient. Distinct starting planes let the
    /// segmentation pick the best-fitting plane per pixel from the first steps.
    pub fn with_plane_prior(mut self, planes: &[[f32; 3]; NUM_PLANES]) -> PlaneNet {
        let device = self.param.weight.val().device();
        let bias: Vec<f32> = planes.iter().flat_map(|p| p.map(|v| v / self.plane_scale as f32)).collect();
        self.param.bias = Some(Param::from_tensor(Tensor::from_data(TensorData::new(bias, [3 * NUM_PLANES]), &device)));
        self
    }
}

fn upsample2(x: Tensor<4>) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    let options =
        InterpolateOptions::new(InterpolateMode::Bilinear).with_align_corners(false).with_output_size([h * 2, w * 2]);
    interpolate(x, options)
}

/// Xavier-uniform weights and zero bias, as the original's arg scope.
fn xavier(shape: [usize; 4], fan_in: usize, fan_out: usize, device: &Device) -> Param<Tensor<4>> {
    let a = (6.0 / (fan_in + fan_out) as f64).sqrt();
    Param::from_tensor(Tensor::random(shape, Distribution::Uniform(-a, a), device))
}

fn zeros(n: usize, device: &Device) -> Option<Param<Tensor<1>>> {
    Some(Param::from_tensor(Tensor::zeros([n], device)))
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, device: &Device) -> Conv2d {
    let p = k / 2;
    let mut layer = Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .init(device);
    layer.weight = xavier([cout, cin, k, k], k * k * cin, k * k * cout, device);
    layer.bias = zeros(cout, device);
    layer
}

fn deconv(cin: usize, cout: usize, device: &Device) -> ConvTranspose2d {
    let mut layer = ConvTranspose2dConfig::new([cin, cout], [3, 3])
        .with_stride([2, 2])
        .with_padding([1, 1])
        .with_padding_out([1, 1])
        .init(device);
    layer.weight = xavier([cin, cout, 3, 3], 9 * cin, 9 * cout, device);
    layer.bias = zeros(cout, device);
    layer
}
