//! Layer cases: the IGEV / RAFT-Stereo convolution blocks (spec §3), the MobileNetV2 trunk
//! with its two block types (spec §5.1) and the full-resolution refinement (ours).

use super::{built, layer_case, LayerCase};
use crate::autograd::Var;
use crate::check::cases::{input, Domain};
use crate::dmio::refinement::Refinement;
use crate::layers::blocks::{
    BasicConv, BasicConv2d, BasicConv3d, BasicConvIn, BlockInit, BottleneckBlock, Conv2x, Conv2xIn,
    FeatureAtt, NormFn, ResidualBlock,
};
use crate::layers::mobilenet::{
    DepthwiseSeparable, InvertedResidual, MobileNetConfig, MobileNetV2,
};
use crate::layers::{ConvSpec, Module};
use crate::tensor::Float;

/// The narrow trunk of the `mobilenet_trunk` case: every width rounds to the minimum of 8 and
/// every stage keeps one block, so that the gradient check over all parameters stays small.
pub const TRUNK_CASE_CONFIG: MobileNetConfig = MobileNetConfig {
    multiplier: 0.05,
    depth_multiplier: 0.1,
};

/// The cases of this family, in a fixed order.
pub fn cases<T: Float>() -> Vec<LayerCase<T>> {
    let any = |s: &[usize]| vec![input(Domain::Any, s)];
    let two = |a: &[usize], b: &[usize]| vec![input(Domain::Any, a), input(Domain::Any, b)];
    vec![
        layer_case("basic_conv2d_bn_train", any(&[2, 3, 5, 5]), |init| {
            let m: BasicConv2d<T> = BasicConv::new(init, ConvSpec::new(3, 4, 3).padding(1));
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("basic_conv3d_bn_eval", any(&[1, 2, 4, 5, 5]), |init| {
            let spec = ConvSpec::new(2, 3, 3).stride(2).padding(1);
            let m: BasicConv3d<T> = BasicConv::new(init, spec);
            m.set_training(false);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("basic_conv3d_deconv_train", any(&[2, 3, 2, 3, 3]), |init| {
            let spec = ConvSpec::new(3, 2, 4).stride(2).padding(1).transposed();
            let m: BasicConv3d<T> = BasicConv::new(init, spec);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        // `cost_agg.conv1_up`: transposed, no BatchNorm (its parameters exist, unused), no ReLU.
        layer_case("basic_conv3d_deconv_no_bn", any(&[1, 3, 2, 3, 3]), |init| {
            let spec = ConvSpec::new(3, 2, 4).stride(2).padding(1).transposed();
            let m: BasicConv3d<T> = BasicConv::with(init, spec, false, false);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("basic_conv_in", any(&[2, 3, 6, 6]), |init| {
            let m = BasicConvIn::<T>::new(init, ConvSpec::new(3, 4, 3).stride(2).padding(1));
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("conv2x_deconv", two(&[2, 4, 3, 3], &[2, 3, 6, 6]), |init| {
            built(Conv2x::<T>::new(init, 4, 3, true), |m, tape, x| {
                m.forward(tape, &x[0], &x[1])
            })
        }),
        // Not transposed (3x3 stride 2: 6 → 3), then resized (nearest, 3 → 4) to the skip.
        layer_case(
            "conv2x_in_resize",
            two(&[1, 3, 6, 6], &[1, 2, 4, 4]),
            |init| {
                built(Conv2xIn::<T>::new(init, 3, 2, false), |m, tape, x| {
                    m.forward(tape, &x[0], &x[1])
                })
            },
        ),
        // The context encoder's BatchNorms are 2-D, so frozen (evaluation mode) in training
        // (spec §18.4). (In training mode the conv biases before a BatchNorm have a zero
        // gradient, which a relative fixture comparison cannot judge.)
        layer_case("residual_block_identity", any(&[2, 4, 5, 5]), |init| {
            let m = ResidualBlock::<T>::new(init, 4, 4, 1, NormFn::Batch, BlockInit::TorchDefault);
            m.set_training(false);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("residual_block_downsample", any(&[2, 3, 6, 6]), |init| {
            let m = ResidualBlock::<T>::new(init, 3, 4, 2, NormFn::Batch, BlockInit::TorchDefault);
            m.set_training(false);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("residual_block_no_norm", any(&[1, 3, 6, 6]), |init| {
            let m = ResidualBlock::<T>::new(init, 3, 4, 2, NormFn::None, BlockInit::TorchDefault);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("bottleneck_block_downsample", any(&[2, 4, 6, 6]), |init| {
            let m =
                BottleneckBlock::<T>::new(init, 4, 8, 2, NormFn::Batch, BlockInit::TorchDefault);
            m.set_training(false);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("bottleneck_block_identity", any(&[1, 8, 4, 4]), |init| {
            let m =
                BottleneckBlock::<T>::new(init, 8, 8, 1, NormFn::Batch, BlockInit::TorchDefault);
            m.set_training(false);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        // IGEV trains with the 2-D BatchNorms frozen (spec §18.4), so evaluation mode here.
        layer_case(
            "feature_att",
            two(&[2, 3, 2, 3, 4], &[2, 4, 3, 4]),
            |init| {
                let m = FeatureAtt::<T>::new(init, 3, 4);
                m.set_training(false);
                built(m, |m, tape, x| m.forward(tape, &x[0], &x[1]))
            },
        ),
        layer_case("mobilenet_ds_block", any(&[2, 4, 5, 5]), |init| {
            let m = DepthwiseSeparable::<T>::new(init, 4, 3, 1);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("mobilenet_ir_block_residual", any(&[2, 3, 4, 4]), |init| {
            let m = InvertedResidual::<T>::new(init, 3, 3, 1);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("mobilenet_ir_block_stride2", any(&[2, 3, 6, 6]), |init| {
            let m = InvertedResidual::<T>::new(init, 3, 4, 2);
            built(m, |m, tape, x| m.forward(tape, &x[0]))
        }),
        // The full-resolution refinement (ours, `dmio::refinement`), 4 wide: the disparity, the
        // guide and the two candidates; 10×10 so that the dilation-8 block sees past the padding.
        layer_case(
            "disparity_refinement",
            vec![
                input(Domain::Any, &[2, 1, 10, 10]),
                input(Domain::Any, &[2, 14, 10, 10]),
                input(Domain::Any, &[2, 2, 10, 10]),
            ],
            |init| {
                built(Refinement::<T>::new(init, 4), |m, tape, x| {
                    m.forward(tape, &x[0], &x[1], &x[2])
                })
            },
        ),
    ]
}

/// The MobileNetV2 trunk at [`TRUNK_CASE_CONFIG`] on `[1, 3, 32, 32]`: its five outputs,
/// flattened and concatenated, in evaluation mode (the 1/32 output is 1x1, where training-mode
/// BatchNorm would see one value per channel).
///
/// Kept out of [`cases`] (and so out of `all_layer_cases` and `dmio selfcheck`): the
/// finite-difference check over its 7,440 parameters takes about 20 s per seed and the f64
/// rounding noise of a 20-layer network reaches its 1e-7 tolerance. Each of its blocks is a case
/// of its own; this assembly is compared with torch (output, input and every parameter
/// gradient) by `tests/all/layers_blocks.rs`.
pub fn trunk_case<T: Float>() -> LayerCase<T> {
    layer_case(
        "mobilenet_trunk",
        vec![input(Domain::Any, &[1, 3, 32, 32])],
        |init| {
            let m = MobileNetV2::<T>::new(init, TRUNK_CASE_CONFIG);
            m.set_training(false);
            built(m, |m, tape, x| {
                let outs: Vec<Var<T>> = m
                    .forward(tape, &x[0])
                    .iter()
                    .map(|o| o.reshape(&[o.value().len()]))
                    .collect();
                Var::concat(&outs.iter().collect::<Vec<_>>(), 0)
            })
        },
    )
}
