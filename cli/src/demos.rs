//! Demonstrations shipped in the binary (`builtin:NAME`), so that the sparse presets run with
//! no file at hand. Each was made by `pofd expert` and `pofd record`; demos/README.md has the
//! commands.

/// (name, .npz bytes)
pub const BUILTIN: [(&str, &[u8]); 8] = [
    ("cartpole-v1", include_bytes!("../../demos/cartpole-v1.npz")),
    (
        "halfcheetah-v4",
        include_bytes!("../../demos/halfcheetah-v4.npz"),
    ),
    ("hopper-v4", include_bytes!("../../demos/hopper-v4.npz")),
    ("humanoid-v4", include_bytes!("../../demos/humanoid-v4.npz")),
    (
        "inverteddoublependulum-v4",
        include_bytes!("../../demos/inverteddoublependulum-v4.npz"),
    ),
    (
        "mountaincar-v0",
        include_bytes!("../../demos/mountaincar-v0.npz"),
    ),
    ("reacher-v4", include_bytes!("../../demos/reacher-v4.npz")),
    ("walker2d-v4", include_bytes!("../../demos/walker2d-v4.npz")),
];

pub fn builtin(name: &str) -> anyhow::Result<&'static [u8]> {
    BUILTIN
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, b)| *b)
        .ok_or_else(|| {
            let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
            anyhow::anyhow!(
                "no builtin demonstration `{name}`; builtin: {}",
                names.join(", ")
            )
        })
}
