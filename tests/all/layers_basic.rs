//! The basic modules (`check::layer_cases::basic`): convolutions, linear, BatchNorm and channel
//! LayerNorm, each against finite differences (inputs and parameters), against the torch module
//! with the same weights, and on 1 and 2 threads.

layer_case_tests!(dmio::check::layer_cases::basic::cases;
    conv2d_s2_bias, conv2d_depthwise, conv3d_p1, conv_transpose2d_k4s2, conv_transpose3d_k4s2,
    linear, batch_norm2d_train_module, batch_norm3d_eval_module,
    restormer_layer_norm, restormer_layer_norm_bias_free,
);
