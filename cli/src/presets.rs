//! Presets: TOML training configurations embedded in the binary.

/// (name, TOML text)
pub const PRESETS: [(&str, &str); 2] = [
    ("cartpole", include_str!("../presets/cartpole.toml")),
    ("hopper", include_str!("../presets/hopper.toml")),
];

pub fn preset(name: &str) -> anyhow::Result<&'static str> {
    PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .ok_or_else(|| {
            let names: Vec<&str> = PRESETS.iter().map(|(n, _)| *n).collect();
            anyhow::anyhow!(
                "unknown preset `{name}`; valid presets: {}",
                names.join(", ")
            )
        })
}
