//! A run's demonstrations, from the source its config names: a .npz file, one shipped in the
//! binary (`builtin:NAME`, so that the sparse presets run with no file at hand; each was
//! made by `pofd expert` and `pofd record`, demos/README.md has the commands), or a demo
//! store.

use pofd_core::demo::Demonstration;
use pofd_demo_store::blocking::BlockingClient;
use pofd_learner::TrainConfig;
use pofd_learner::config::DemoSource;

use crate::error::{Error, Result, Within};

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

/// The .npz bytes of builtin demonstration `name`.
pub fn builtin(name: &str) -> Result<&'static [u8]> {
    BUILTIN
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, b)| *b)
        .ok_or_else(|| {
            let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
            Error::Invalid(format!(
                "no builtin demonstration `{name}`; builtin: {}",
                names.join(", ")
            ))
        })
}

/// The config's demonstrations, read and checked against its env (None when it names none).
/// One in a demo store needs `store`.
pub fn load(
    config: &TrainConfig,
    store: Option<&mut BlockingClient>,
) -> Result<Option<Demonstration>> {
    let Some(source) = config.demo_source()? else {
        return Ok(None);
    };
    let spec = pofd_core::env::spec(&config.env)?;
    let bytes = match &source {
        DemoSource::Store(id) => {
            let store = store.ok_or_else(|| {
                Error::Invalid(format!(
                    "demos = `{source}` lives in a demo store: train with `pofd up` or `pofd \
                     learner --store URL`"
                ))
            })?;
            let demo = store.demo(id)?;
            if demo.env_id != config.env {
                return Err(Error::Invalid(format!(
                    "demonstration `{id}` is of {}, the run trains {}",
                    demo.env_id, config.env
                )));
            }
            return Ok(Some(demo));
        }
        DemoSource::Builtin(name) => builtin(name)?.to_vec(),
        DemoSource::File(path) => std::fs::read(path)
            .within(|| format!("cannot read demonstrations {}", path.display()))?,
    };
    let name = source.to_string();
    let (demo, _notes) = pofd_demo_store::npz::import(&bytes, spec, &name)
        .within(|| format!("demonstrations {name}"))?;
    Ok(Some(demo))
}
