//! Convolution layers with a fast backward pass on the CPU backend.
//!
//! burn's `flex` backend has no convolution backward of its own: burn's generic fallback takes
//! the weight gradient as a convolution over swapped batch/channel axes (the output gradient
//! as a kernel the size of the image, with the batch as its input channels), which lands on
//! flex's scalar small-channel path, and the input gradient through a transposed convolution.
//! Here every convolution of the network, forward and backward, is one im2col or col2im around
//! a GEMM of the `gemm` crate ([`kernels`]): for `conv2d`, the forward W·col(x), the weight
//! gradient Σ_b dy·col(x)ᵀ and the input gradient (stride 1: a forward convolution of dy by the
//! turned weight; otherwise col2im(Wᵀ·dy)); for the decoder's transposed convolutions, the
//! forward col2im(Wᵀ·x), the input gradient W·col(dy) and the weight gradient Σ_b x·col(dy)ᵀ.
//! They plug in through burn's backend extension: operations `conv2d_train` and
//! `conv_transpose2d_train` whose flex implementation is ours and whose autodiff implementation
//! registers our backward step.
//!
//! [`conv2d`] and [`conv_transpose2d`] take a layer and an input. On other devices (wgpu,
//! CUDA: their convolutions have implicit-GEMM backward passes) they call the layer's own
//! `forward`, as they do for the few configurations the kernels do not cover (grouped
//! convolutions, a layer without bias, non-f32 tensors, "same" padding), which then run on burn's
//! own code.
pub mod kernels;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::NodeId;
use burn::backend::flex::FlexTensor;
use burn::backend::ops::conv::calculate_conv_transpose_output_size;
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, DispatchDevice, Flex};
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::PaddingConfig2d;
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{DType, Shape, Tensor, TensorData};
use kernels::Window;
use std::borrow::Cow;
use std::sync::atomic::{AtomicBool, Ordering};

/// A convolution whose backward pass is ours (see the module docs).
#[backend_extension(Flex, Autodiff)]
pub trait ConvBackend: burn::backend::Backend {
    /// `conv2d(x, weight, bias)` as burn's, with our backward pass under autodiff.
    fn conv2d_train(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self>;

    /// `conv_transpose2d(x, weight, bias)` as burn's, with our weight gradient under autodiff.
    fn conv_transpose2d_train(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self>;
}

impl ConvBackend for Flex {
    fn conv2d_train(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, options: ConvOptions<2>) -> FlexTensor {
        conv2d_forward(&x, &weight, &bias, &options).unwrap_or_else(|| Flex::conv2d(x, weight, Some(bias), options))
    }

    fn conv_transpose2d_train(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        options: ConvTransposeOptions<2>,
    ) -> FlexTensor {
        conv_transpose2d_forward(&x, &weight, &bias, &options)
            .unwrap_or_else(|| Flex::conv_transpose2d(x, weight, Some(bias), options))
    }
}

/// The f32 elements of a flex tensor in row-major order (borrowed when contiguous).
pub fn f32_data(t: &FlexTensor) -> Option<Cow<'_, [f32]>> {
    if t.dtype() != DType::F32 {
        return None;
    }
    match t.as_slice::<f32>() {
        Some(s) => Some(Cow::Borrowed(s)),
        None => t.to_contiguous().as_slice::<f32>().map(|s| Cow::Owned(s.to_vec())),
    }
}

pub fn flex_tensor(data: Vec<f32>, shape: [usize; 4]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape))
}

pub fn dims4(t: &FlexTensor) -> [usize; 4] {
    let s = t.layout().shape();
    [s[0], s[1], s[2], s[3]]
}

/// The window of a convolution of `x` ([B, C, H, W]) by a `kh`×`kw` kernel: the source is x.
fn conv_window(x: [usize; 4], kh: usize, kw: usize, options: &ConvOptions<2>) -> Window {
    let out = |n: usize, k: usize, i: usize| {
        let (pb, pe) = options.padding[i];
        let span = options.dilation[i] * (k - 1) + 1;
        (n + pb + pe).checked_sub(span).map_or(0, |v| v / options.stride[i] + 1)
    };
    Window {
        c: x[1],
        h: x[2],
        w: x[3],
        kh,
        kw,
        stride: options.stride,
        pad: options.padding_begin(),
        dilation: options.dilation,
        oh: out(x[2], kh, 0),
        ow: out(x[3], kw, 1),
    }
}

/// The window of a transposed convolution from `x` ([B, C, H, W]) to `y` ([B, O, oh, ow]):
/// the forward convolution it is the adjoint of, sampling y at x's grid.
pub fn conv_transpose_window(
    x: [usize; 4],
    y: [usize; 4],
    kh: usize,
    kw: usize,
    options: &ConvTransposeOptions<2>,
) -> Window {
    Window {
        c: y[1],
        h: y[2],
        w: y[3],
        kh,
        kw,
        stride: options.stride,
        pad: options.padding,
        dilation: options.dilation,
        oh: x[2],
        ow: x[3],
    }
}

pub fn conv_transpose_out(x: [usize; 4], weight: [usize; 4], options: &ConvTransposeOptions<2>) -> [usize; 4] {
    let o = |i: usize| {
        calculate_conv_transpose_output_size(
            weight[2 + i],
            options.stride[i],
            options.padding[i],
            options.padding_out[i],
            options.dilation[i],
            x[2 + i],
        )
    };
    [x[0], weight[1], o(0), o(1)]
}

/// Whether the kernels cover a layer: ungrouped, f32.
pub fn covered(groups: usize, tensors: &[&FlexTensor]) -> bool {
    groups == 1 && tensors.iter().all(|t| t.dtype() == DType::F32)
}

/// Forward convolution on flex tensors; None outside what the kernels cover.
pub fn conv2d_forward(
    x: &FlexTensor,
    w: &FlexTensor,
    bias: &FlexTensor,
    options: &ConvOptions<2>,
) -> Option<FlexTensor> {
    if !covered(options.groups, &[x, w, bias]) {
        return None;
    }
    let (xs, ws) = (dims4(x), dims4(w));
    let g = conv_window(xs, ws[2], ws[3], options);
    let (xd, wd, bd) = (f32_data(x)?, f32_data(w)?, f32_data(bias)?);
    let y = kernels::forward(&wd, ws[0], &xd, xs[0], &g, Some(&bd));
    Some(flex_tensor(y, [xs[0], ws[0], g.oh, g.ow]))
}

/// Transposed convolution on flex tensors: col2im(Wᵀ·x) + bias; None outside what the kernels cover.
pub fn conv_transpose2d_forward(
    x: &FlexTensor,
    w: &FlexTensor,
    bias: &FlexTensor,
    options: &ConvTransposeOptions<2>,
) -> Option<FlexTensor> {
    if !covered(options.groups, &[x, w, bias]) {
        return None;
    }
    let (xs, ws) = (dims4(x), dims4(w));
    let ys = conv_transpose_out(xs, ws, options);
    let g = conv_transpose_window(xs, ys, ws[2], ws[3], options);
    let (xd, wd, bd) = (f32_data(x)?, f32_data(w)?, f32_data(bias)?);
    let mut y = kernels::input_grad(&wd, ws[0], &xd, xs[0], &g);
    let plane = ys[2] * ys[3];
    for yb in y.chunks_mut(ys[1] * plane) {
        for (p, &v) in yb.chunks_mut(plane).zip(bd.iter()) {
            p.iter_mut().for_each(|e| *e += v);
        }
    }
    Some(flex_tensor(y, ys))
}

/// Input gradient of a convolution. Stride 1 (no dilation, padding within the kernel): a
/// forward convolution of dy by the turned, transposed weight (its GEMM runs over all output
/// channels and kernel taps at once); otherwise col2im(Wᵀ·dy).
pub fn conv2d_input_grad(
    xs: [usize; 4],
    w: &FlexTensor,
    dy: &FlexTensor,
    options: &ConvOptions<2>,
) -> Option<FlexTensor> {
    let (ws, ys) = (dims4(w), dims4(dy));
    let (wd, dyd) = (f32_data(w)?, f32_data(dy)?);
    let g = conv_window(xs, ws[2], ws[3], options);
    let unit = options.stride == [1, 1] && options.dilation == [1, 1];
    let [pt, pl] = options.padding_begin();
    let dx = if unit && pt < ws[2] && pl < ws[3] {
        let flipped = kernels::flipped_transpose(&wd, ws[0], ws[1], ws[2], ws[3]);
        let back = Window {
            c: ys[1],
            h: ys[2],
            w: ys[3],
            kh: ws[2],
            kw: ws[3],
            stride: [1, 1],
            pad: [ws[2] - 1 - pt, ws[3] - 1 - pl],
            dilation: [1, 1],
            oh: xs[2],
            ow: xs[3],
        };
        kernels::forward(&flipped, ws[1], &dyd, ys[0], &back, None)
    } else {
        kernels::input_grad(&wd, ws[0], &dyd, ys[0], &g)
    };
    Some(flex_tensor(dx, xs))
}

/// Weight gradient of a convolution on flex tensors: Σ_b dy[b]·col(x[b])ᵀ.
pub fn conv2d_weight_grad(
    x: &FlexTensor,
    ws: [usize; 4],
    dy: &FlexTensor,
    options: &ConvOptions<2>,
) -> Option<FlexTensor> {
    let xs = dims4(x);
    let (xd, dyd) = (f32_data(x)?, f32_data(dy)?);
    let g = conv_window(xs, ws[2], ws[3], options);
    Some(flex_tensor(kernels::weight_grad(&dyd, ws[0], &xd, xs[0], &g), ws))
}

fn bias_grad(dy: &FlexTensor) -> Option<FlexTensor> {
    let [b, m, _, _] = dims4(dy);
    let d = f32_data(dy)?;
    Some(FlexTensor::from_data(TensorData::new(kernels::bias_grad(&d, m, b), [m])))
}

#[derive(Debug)]
struct Conv2dStep;

impl Backward<Flex, 3> for Conv2dStep {
    type State = (NodeId, NodeId, ConvOptions<2>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x_state, w_state, options) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let w: FlexTensor = checkpointer.retrieve_node_output(w_state);
        let ours = covered(options.groups, &[&x, &w, &dy]);
        if let Some(node) = node_x {
            let g = ours
                .then(|| conv2d_input_grad(dims4(&x), &w, &dy, &options))
                .flatten()
                .unwrap_or_else(|| Flex::conv2d_x_backward(x.clone(), w.clone(), dy.clone(), options.clone()));
            grads.register::<Flex>(node.id, g);
        }
        if let Some(node) = node_w {
            let g = ours
                .then(|| conv2d_weight_grad(&x, dims4(&w), &dy, &options))
                .flatten()
                .unwrap_or_else(|| Flex::conv2d_weight_backward(x.clone(), w.clone(), dy.clone(), options.clone()));
            grads.register::<Flex>(node.id, g);
        }
        if let Some(node) = node_b {
            let m = dims4(&w)[0];
            let g = ours
                .then(|| bias_grad(&dy))
                .flatten()
                .unwrap_or_else(|| Flex::conv2d_bias_backward(x, FlexTensor::zeros(Shape::new([m]), DType::F32), dy));
            grads.register::<Flex>(node.id, g);
        }
    }
}

#[derive(Debug)]
struct ConvTranspose2dStep;

impl Backward<Flex, 3> for ConvTranspose2dStep {
    type State = (NodeId, NodeId, ConvTransposeOptions<2>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x_state, w_state, options) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let w: FlexTensor = checkpointer.retrieve_node_output(w_state);
        let ours = covered(options.groups, &[&x, &w, &dy]);
        let (xs, ws) = (dims4(&x), dims4(&w));
        if let Some(node) = node_x {
            let d = ours.then(|| conv_transpose2d_input_grad(xs, &w, &dy, &options)).flatten();
            let d = d.unwrap_or_else(|| Flex::conv_transpose2d_x_backward(w.clone(), dy.clone(), options.clone()));
            grads.register::<Flex>(node.id, d);
        }
        if let Some(node) = node_w {
            let d = ours.then(|| conv_transpose2d_weight_grad(&x, ws, &dy, &options)).flatten();
            let d = d.unwrap_or_else(|| {
                Flex::conv_transpose2d_weight_backward(x.clone(), w.clone(), dy.clone(), options.clone())
            });
            grads.register::<Flex>(node.id, d);
        }
        if let Some(node) = node_b {
            let d = ours.then(|| bias_grad(&dy)).flatten().unwrap_or_else(|| {
                Flex::conv_transpose2d_bias_backward(x, FlexTensor::zeros(Shape::new([ws[1]]), DType::F32), dy)
            });
            grads.register::<Flex>(node.id, d);
        }
    }
}

/// Input gradient of a transposed convolution: W·col(dy), a forward convolution of dy by the
/// same weight.
pub fn conv_transpose2d_input_grad(
    xs: [usize; 4],
    w: &FlexTensor,
    dy: &FlexTensor,
    options: &ConvTransposeOptions<2>,
) -> Option<FlexTensor> {
    let (ws, ys) = (dims4(w), dims4(dy));
    let g = conv_transpose_window(xs, ys, ws[2], ws[3], options);
    let (wd, dyd) = (f32_data(w)?, f32_data(dy)?);
    Some(flex_tensor(kernels::forward(&wd, ws[0], &dyd, ys[0], &g, None), xs))
}

/// Weight gradient of a transposed convolution: Σ_b x[b]·col(dy[b])ᵀ.
pub fn conv_transpose2d_weight_grad(
    x: &FlexTensor,
    ws: [usize; 4],
    dy: &FlexTensor,
    options: &ConvTransposeOptions<2>,
) -> Option<FlexTensor> {
    let (xs, ys) = (dims4(x), dims4(dy));
    let g = conv_transpose_window(xs, ys, ws[2], ws[3], options);
    let (xd, dyd) = (f32_data(x)?, f32_data(dy)?);
    Some(flex_tensor(kernels::weight_grad(&xd, ws[0], &dyd, xs[0], &g), ws))
}

impl<C: CheckpointStrategy> ConvBackend for Autodiff<Flex, C> {
    fn conv2d_train(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        let prep = Conv2dStep.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful();
        match prep {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let w_state = prep.checkpoint(&weight);
                let y = Flex::conv2d_train(
                    x.into_primitive(),
                    weight.into_primitive(),
                    bias.into_primitive(),
                    options.clone(),
                );
                prep.finish((x_state, w_state, options), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::conv2d_train(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                options,
            )),
        }
    }

    fn conv_transpose2d_train(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        options: ConvTransposeOptions<2>,
    ) -> FloatTensor<Self> {
        let prep = ConvTranspose2dStep.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful();
        match prep {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let w_state = prep.checkpoint(&weight);
                let y = Flex::conv_transpose2d_train(
                    x.into_primitive(),
                    weight.into_primitive(),
                    bias.into_primitive(),
                    options.clone(),
                );
                prep.finish((x_state, w_state, options), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::conv_transpose2d_train(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                options,
            )),
        }
    }
}

static KERNELS: AtomicBool = AtomicBool::new(true);

/// Turns our CPU kernels off (true: on, the default), so that a benchmark can time burn's own
/// convolutions in the same binary.
pub fn use_kernels(on: bool) {
    KERNELS.store(on, Ordering::Relaxed);
}

/// Whether `x` lives on the flex backend (with or without autodiff) and the kernels are on.
fn on_flex(x: &Tensor<4>) -> bool {
    KERNELS.load(Ordering::Relaxed) && matches!(x.device().without_autodiff().as_dispatch(), DispatchDevice::Flex(_))
}

/// `layer.forward(x)`, with our backward pass on the CPU backend.
pub fn conv2d(layer: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let (Some(bias), true) = (layer.bias.as_ref(), on_flex(&x)) else {
        return layer.forward(x);
    };
    let padding = match &layer.padding {
        PaddingConfig2d::Explicit(top, left, bottom, right) => [(*top, *bottom), (*left, *right)],
        PaddingConfig2d::Valid => [(0, 0), (0, 0)],
        PaddingConfig2d::Same => return layer.forward(x),
    };
    let options = ConvOptions::new_with_padding(layer.stride, padding, layer.dilation, layer.groups);
    Tensor::from_dispatch(Dispatch::conv2d_train(
        x.into_dispatch(),
        layer.weight.val().into_dispatch(),
        bias.val().into_dispatch(),
        options,
    ))
}

/// `layer.forward(x)`, with our weight gradient on the CPU backend.
pub fn conv_transpose2d(layer: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    let (Some(bias), true) = (layer.bias.as_ref(), on_flex(&x)) else {
        return layer.forward(x);
    };
    let options =
        ConvTransposeOptions::new(layer.stride, layer.padding, layer.padding_out, layer.dilation, layer.groups);
    Tensor::from_dispatch(Dispatch::conv_transpose2d_train(
        x.into_dispatch(),
        layer.weight.val().into_dispatch(),
        bias.val().into_dispatch(),
        options,
    ))
}
