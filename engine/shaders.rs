//! The WGSL sources of every kernel family, compiled into the binary from `shaders/`.

macro_rules! shaders {
    ($($name:literal = [$($part:literal),+]),* $(,)?) => {
        /// (name, source) of every shader: the files `shaders/PART.wgsl` of its parts joined in
        /// order — a directive part (`prelude/enable_f16`) first, then the kernel, then the
        /// preludes it uses (WGSL declarations may come in any order, directives must come
        /// first): one final module each, validated by naga as such.
        pub const ALL: &[(&str, &str)] = &[
            $(($name, concat!($(include_str!(concat!("../shaders/", $part, ".wgsl")), "\n"),+))),*
        ];

        /// (name, parts) of every shader: which files `shaders/PART.wgsl` it is joined from.
        pub const PARTS: &[(&str, &[&str])] = &[$(($name, &[$($part),+])),*];
    };
}

shaders!(
    "linear" = [
        "linear",
        "prelude/activations",
        "prelude/linear_epilogue",
        "prelude/weights_f32"
    ],
    "linear_f16" = [
        "prelude/enable_f16",
        "linear",
        "prelude/activations",
        "prelude/linear_epilogue",
        "prelude/weights_f16"
    ],
    "linear_subgroup" = [
        "linear_subgroup",
        "prelude/activations",
        "prelude/linear_epilogue",
        "prelude/weights_f32"
    ],
    "linear_subgroup_f16" = [
        "prelude/enable_f16",
        "linear_subgroup",
        "prelude/activations",
        "prelude/linear_epilogue",
        "prelude/weights_f16"
    ],
    "encoder_layer" = [
        "encoder_layer",
        "prelude/activations",
        "prelude/weights_f32"
    ],
    "encoder_layer_f16" = [
        "prelude/enable_f16",
        "encoder_layer",
        "prelude/activations",
        "prelude/weights_f16"
    ],
    "layer_norm" = ["layer_norm"],
    "attention" = ["attention"],
    "film" = ["film"],
    "conv1d" = ["conv1d"],
    "upsample" = ["upsample"],
    "conv3d" = ["conv3d"],
    "pool" = ["pool"],
    "elementwise" = ["elementwise"],
    "embedding" = ["embedding"],
    "sampler" = ["sampler"],
    "random" = ["random"],
    "probe" = ["probe"],
    "policy_act" = ["policy_act", "prelude/activations"],
);

/// The source of shader `name`, if it is in the registry.
pub fn source(name: &str) -> Option<&'static str> {
    ALL.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}
