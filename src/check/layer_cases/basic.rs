//! Layer cases: the basic modules (convolutions, linear, BatchNorm, channel LayerNorm).

use super::{built, layer_case, LayerCase};
use crate::check::cases::{input, Domain};
use crate::layers::{BatchNorm, ChannelLayerNorm, Conv2d, Conv3d, ConvSpec, Linear, Module};
use crate::tensor::Float;

/// The cases of this family, in a fixed order.
pub fn cases<T: Float>() -> Vec<LayerCase<T>> {
    let any = |s: &[usize]| vec![input(Domain::Any, s)];
    vec![
        layer_case("conv2d_s2_bias", any(&[2, 3, 7, 6]), |init| {
            let conv: Conv2d<T> = ConvSpec::new(3, 4, 3).stride(2).padding(1).build(init);
            built(conv, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("conv2d_depthwise", any(&[1, 4, 5, 5]), |init| {
            let spec = ConvSpec::new(4, 4, 3).padding(1).groups(4).no_bias();
            let conv: Conv2d<T> = spec.build(init);
            built(conv, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("conv3d_p1", any(&[1, 2, 3, 4, 5]), |init| {
            let conv: Conv3d<T> = ConvSpec::new(2, 3, 3).padding(1).build(init);
            built(conv, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("conv_transpose2d_k4s2", any(&[1, 3, 3, 4]), |init| {
            let spec = ConvSpec::new(3, 2, 4).stride(2).padding(1).transposed();
            let conv: Conv2d<T> = spec.build(init);
            built(conv, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("conv_transpose3d_k4s2", any(&[1, 2, 2, 3, 3]), |init| {
            let spec = ConvSpec::new(2, 2, 4).stride(2).padding(1).transposed();
            let conv: Conv3d<T> = spec.no_bias().build(init);
            built(conv, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("linear", any(&[2, 4, 5]), |init| {
            built(Linear::<T>::new(init, 5, 3), |m, tape, x| {
                m.forward(tape, &x[0])
            })
        }),
        layer_case("batch_norm2d_train_module", any(&[2, 3, 4, 5]), |init| {
            built(BatchNorm::<T>::new(init, 3, 2), |m, tape, x| {
                m.forward(tape, &x[0])
            })
        }),
        layer_case("batch_norm3d_eval_module", any(&[2, 3, 2, 3, 4]), |init| {
            let bn = BatchNorm::<T>::new(init, 3, 3);
            bn.set_training(false);
            built(bn, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case("restormer_layer_norm", any(&[2, 4, 3, 3]), |init| {
            let ln = ChannelLayerNorm::<T>::new(&init.sub("body"), 4);
            built(ln, |m, tape, x| m.forward(tape, &x[0]))
        }),
        layer_case(
            "restormer_layer_norm_bias_free",
            any(&[2, 4, 3, 3]),
            |init| {
                let ln = ChannelLayerNorm::<T>::bias_free(&init.sub("body"), 4);
                built(ln, |m, tape, x| m.forward(tape, &x[0]))
            },
        ),
    ]
}
