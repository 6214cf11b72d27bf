//! The attention modules (`check::layer_cases::attention`): channel self-attention, gated
//! feed-forward network, the context-branch module and agent attention, each against finite
//! differences (inputs and parameters), against our torch mirror with the same weights, and on 1
//! and 2 threads; plus their identity start (spec §18.5), the spatial equivariance of the channel
//! attention, and the state_dict names and shapes at full width (spec §20.6).

use dmio::autograd::Tape;
use dmio::check::layer_cases::randomize;
use dmio::layers::agent_attention::AgentAttention;
use dmio::layers::channel_attention::{ChannelAttention, ContextAttention};
use dmio::layers::{Init, Module};
use dmio::tensor::random::{rng, uniform};
use dmio::tensor::{Float, Tensor};

layer_case_tests!(dmio::check::layer_cases::attention::cases;
    channel_attention, gdfn_smish, gdfn_gelu, context_attention, context_attention_ffn,
    agent_attention_p2, agent_attention_p3,
);

/// The output of `forward` on `x`, recording nothing.
fn run<T: Float>(
    x: &Tensor<T>,
    forward: impl Fn(&Tape<T>, &dmio::autograd::Var<T>) -> dmio::autograd::Var<T>,
) -> Tensor<T> {
    let tape = Tape::inference();
    forward(&tape, &tape.leaf(x.clone())).value().clone()
}

fn bits<T: Float>(t: &Tensor<T>) -> Vec<u64> {
    t.data()
        .iter()
        .map(|v| v.to_f64().unwrap().to_bits())
        .collect()
}

/// With their default initialisation (`project_out` / `proj` zero, spec §18.5) both attention
/// blocks are exactly the identity: the output has the input's bits, in f32 and f64.
#[test]
fn zero_initialised_blocks_are_the_identity() {
    fn check<T: Float>() {
        let mut r = rng(11);
        for (seed, shape) in [(1, [2, 8, 3, 4]), (2, [1, 8, 4, 5])] {
            let x: Tensor<T> = uniform::<f64>(&shape, -2.0, 2.0, &mut r).cast();
            let ca = ChannelAttention::<T>::new(&Init::new(seed), 8, 2);
            let y = run(&x, |tape, v| ca.forward(tape, v));
            assert_eq!(
                bits(&y),
                bits(&x),
                "ChannelAttention ({}) is not the identity",
                T::NAME
            );
            for pool in [2, 3, 7] {
                let aa = AgentAttention::<T>::new(&Init::new(seed), 8, 2, pool);
                let y = run(&x, |tape, v| aa.forward(tape, v));
                assert_eq!(
                    bits(&y),
                    bits(&x),
                    "AgentAttention P = {pool} ({}) is not the identity",
                    T::NAME
                );
            }
        }
    }
    check::<f32>();
    check::<f64>();
}

/// `x [B, C, h, w]` with its pixels reordered: output pixel `j` is input pixel `perm[j]`.
fn permute_pixels(x: &Tensor<f64>, perm: &[usize]) -> Tensor<f64> {
    let n = perm.len();
    let mut out = x.clone();
    for (dst, src) in out.data_mut().chunks_mut(n).zip(x.data().chunks(n)) {
        for (j, &p) in perm.iter().enumerate() {
            dst[j] = src[p];
        }
    }
    out
}

fn max_diff(a: &Tensor<f64>, b: &Tensor<f64>) -> f64 {
    a.data()
        .iter()
        .zip(b.data())
        .fold(0.0, |m, (a, b)| m.max((a - b).abs()))
}

/// The channel attention is global over space: apart from its depthwise 3×3 convolution every
/// step is per pixel or a sum over all pixels, so with a centre-only depthwise kernel the block
/// commutes with any reordering of the pixels, `CA(πx) = π CA(x)` (to 1e-12 in f64, at redrawn
/// parameters). A mix-up of the spatial and channel axes in the head reshapes breaks this. With
/// the full 3×3 kernel the same permutation must change the result (the check is sensitive).
#[test]
fn channel_attention_commutes_with_pixel_permutations() {
    let (h, w) = (3, 4);
    let ca = ChannelAttention::<f64>::new(&Init::new(3), 8, 2);
    let mut r = rng(3);
    randomize(&ca, &mut r);
    let x: Tensor<f64> = uniform(&[2, 8, h, w], -2.0, 2.0, &mut r);
    let perm = [7, 2, 11, 0, 5, 9, 1, 10, 3, 8, 6, 4];
    let forward = |x: &Tensor<f64>| run(x, |tape, v| ca.forward(tape, v));

    let full = max_diff(
        &forward(&permute_pixels(&x, &perm)),
        &permute_pixels(&forward(&x), &perm),
    );
    assert!(
        full > 1e-3,
        "the 3×3 depthwise kernel should break equivariance, difference {full:.3e}"
    );

    let mut centre_only = Tensor::clone(&ca.qkv_dwconv.weight.value());
    for (i, v) in centre_only.data_mut().iter_mut().enumerate() {
        if i % 9 != 4 {
            *v = 0.0;
        }
    }
    ca.qkv_dwconv.weight.set_value(centre_only);
    let diff = max_diff(
        &forward(&permute_pixels(&x, &perm)),
        &permute_pixels(&forward(&x), &perm),
    );
    assert!(diff <= 1e-12, "CA(πx) and π CA(x) differ by {diff:.3e}");
    assert!(
        max_diff(&forward(&x), &x) > 1e-2,
        "the block should not be the identity here"
    );
}

/// Names and shapes, in state_dict order, and parameter counts.
fn names_and_shapes(m: &dyn Module<f32>) -> Vec<(String, Vec<usize>)> {
    m.parameters()
        .iter()
        .map(|p| (p.name().to_string(), p.value().shape().to_vec()))
        .collect()
}

fn expect(prefix: &str, table: &[(&str, &[usize])]) -> Vec<(String, Vec<usize>)> {
    table
        .iter()
        .map(|(n, s)| (format!("{prefix}.{n}"), s.to_vec()))
        .collect()
}

/// Spec §20.6 at the model's widths: `context_att.{0,1,2}` (C = 128, 4 heads), with and without
/// the FFN, and `update_block.agent_att` (C = 128, 4 heads, 7×7 agents); parameter counts
/// 69,252 per context level and 86,792 for the agent attention.
#[test]
fn full_width_names_and_shapes_match_the_spec() {
    let root = Init::new(0);
    let ca_table: &[(&str, &[usize])] = &[
        ("norm1.body.weight", &[128]),
        ("norm1.body.bias", &[128]),
        ("attn.temperature", &[4, 1, 1]),
        ("attn.qkv.weight", &[384, 128, 1, 1]),
        ("attn.qkv_dwconv.weight", &[384, 1, 3, 3]),
        ("attn.project_out.weight", &[128, 128, 1, 1]),
    ];
    let ffn_table: &[(&str, &[usize])] = &[
        ("norm2.body.weight", &[128]),
        ("norm2.body.bias", &[128]),
        ("ffn.project_in.weight", &[680, 128, 1, 1]),
        ("ffn.dwconv.weight", &[680, 1, 3, 3]),
        ("ffn.project_out.weight", &[128, 340, 1, 1]),
    ];
    let mut total = 0;
    for level in 0..3 {
        let prefix = format!("context_att.{level}");
        let scope = root.sub("context_att").sub(level);
        let plain = ContextAttention::<f32>::new(&scope, 128, 4, false);
        assert_eq!(names_and_shapes(&plain), expect(&prefix, ca_table));
        assert_eq!(plain.parameter_count(), 69_252);
        total += plain.parameter_count();
        let with_ffn = ContextAttention::<f32>::new(&scope, 128, 4, true);
        let mut table = expect(&prefix, ca_table);
        table.extend(expect(&prefix, ffn_table));
        assert_eq!(names_and_shapes(&with_ffn), table);
    }
    assert_eq!(total, 207_756);

    let aa = AgentAttention::<f32>::new(&root.sub("update_block").sub("agent_att"), 128, 4, 7);
    let aa_table: &[(&str, &[usize])] = &[
        ("norm.weight", &[128]),
        ("norm.bias", &[128]),
        ("q.weight", &[128, 128]),
        ("q.bias", &[128]),
        ("kv.weight", &[256, 128]),
        ("kv.bias", &[256]),
        ("an_bias", &[4, 49, 7, 7]),
        ("na_bias", &[4, 49, 7, 7]),
        ("dwc.weight", &[128, 1, 3, 3]),
        ("dwc.bias", &[128]),
        ("proj.weight", &[128, 128]),
        ("proj.bias", &[128]),
    ];
    assert_eq!(
        names_and_shapes(&aa),
        expect("update_block.agent_att", aa_table)
    );
    assert_eq!(aa.parameter_count(), 86_792);
    let temperature = ContextAttention::<f32>::new(&root, 128, 4, false)
        .ca
        .temperature;
    assert!(
        temperature.value().data().iter().all(|&t| t == 1.0),
        "temperature starts at 1"
    );
    // The position biases start as N(0, 0.02²): 19,208 draws each, so the sample standard
    // deviation is within 0.02 · (1 ± 0.03) with overwhelming probability, the mean near 0.
    for bias in [&aa.an_bias, &aa.na_bias] {
        let data = bias.value().data().to_vec();
        let n = data.len() as f64;
        let mean = data.iter().map(|&v| v as f64).sum::<f64>() / n;
        let std = (data.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(
            mean.abs() < 1e-3 && (std - 0.02).abs() < 6e-4,
            "{}: mean {mean:.2e}, std {std:.4}",
            bias.name()
        );
    }
}
