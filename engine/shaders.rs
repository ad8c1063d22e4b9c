//! The WGSL sources of every kernel family, compiled into the binary from `shaders/`.

macro_rules! shaders {
    ($($name:literal),* $(,)?) => {
        /// (name, source) of every shader, in `shaders/NAME.wgsl`.
        pub const ALL: &[(&str, &str)] = &[
            $(($name, include_str!(concat!("../shaders/", $name, ".wgsl")))),*
        ];
    };
}

shaders!(
    "linear",
    "linear_subgroup",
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
);

/// The source of shader `name`, if it is in the registry.
pub fn source(name: &str) -> Option<&'static str> {
    ALL.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}
