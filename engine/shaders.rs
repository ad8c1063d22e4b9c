//! The WGSL sources of every kernel family, compiled into the binary from `shaders/`.

macro_rules! shaders {
    ($($name:literal $(with $prelude:literal)?),* $(,)?) => {
        /// (name, source) of every shader, in `shaders/NAME.wgsl`, with the prelude it uses
        /// (`shaders/prelude/*.wgsl`) joined after it (WGSL declarations may come in any order,
        /// directives must come first): one final module each.
        pub const ALL: &[(&str, &str)] = &[
            $(($name, concat!(
                include_str!(concat!("../shaders/", $name, ".wgsl")),
                $("\n", include_str!(concat!("../shaders/prelude/", $prelude, ".wgsl")),)?
            ))),*
        ];
    };
}

shaders!(
    "linear" with "activations",
    "linear_subgroup" with "activations",
    "layer_norm",
    "attention",
    "film",
    "conv1d",
    "upsample",
    "conv3d",
    "pool",
    "elementwise",
    "embedding",
    "sampler",
    "random",
    "probe",
    "policy_act" with "activations",
);

/// The source of shader `name`, if it is in the registry.
pub fn source(name: &str) -> Option<&'static str> {
    ALL.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}
