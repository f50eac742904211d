//! `pofd export --checkpoint C --onnx FILE`: a checkpoint's policy as an ONNX model, its
//! observation normaliser folded in ([`pofd_proto::onnx`] has the graph).

use std::path::PathBuf;

use pofd_core::policy::agent::ActionKind;
use pofd_core::policy::weights::PolicyWeights;
use pofd_learner::checkpoint::Checkpoint;

#[derive(clap::Args)]
pub struct ExportArgs {
    /// The checkpoint whose policy to export.
    #[arg(long)]
    checkpoint: PathBuf,
    /// The ONNX file to write.
    #[arg(long)]
    onnx: PathBuf,
}

pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let ckpt = Checkpoint::load(&args.checkpoint)?;
    let weights = PolicyWeights::from_bytes(&ckpt.weights)?;
    super::write_file(&args.onnx, &pofd_proto::onnx::policy_model(&weights))?;
    let agent = &weights.agent;
    let outputs = match agent.kind {
        ActionKind::Gaussian { dim, .. } => format!("action float32 [batch, {dim}]"),
        ActionKind::Discrete { n } => {
            format!("action int64 [batch] (the most likely), logits float32 [batch, {n}]")
        }
    };
    eprintln!(
        "wrote {}: {} policy version {}; input obs float64 [batch, {}], output {outputs}",
        args.onnx.display(),
        ckpt.meta.config.env,
        weights.version,
        agent.obs_dim
    );
    Ok(())
}
