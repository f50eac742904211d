//! `pofd bench backends`: what the hand-written policy paths save over burn, measured in one
//! run on the same network and loss.

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Tensor, TensorData};
use pofd_core::Backend;
use pofd_core::policy::{Agent, Decision, PolicyConfig};
use pofd_core::stats::median;
use rand::{Rng, SeedableRng};

use crate::Error;
use crate::adam::Adam;
use crate::config::PpoConfig;
use crate::ppo;
use crate::update::{self, Batch, SharedSettings};

/// Medians over `reps` of the hand-written inference and PPO step against the same network
/// and loss in burn (flex, ndarray), on `env`'s network: one row per path, microseconds for
/// inference of 1, 8 and 64 observations and a PPO minibatch step of 64 and 2048.
pub fn backends(env: &str, reps: usize) -> Result<Vec<(String, Vec<f64>)>, Error> {
    if reps == 0 {
        return Err(Error::Config("--reps must be at least 1".into()));
    }
    let spec = pofd_core::env::spec(env)?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    let agent = Agent::new(spec, 0, &PolicyConfig::default(), &Backend::Flex.device());
    let time_us = |reps: usize, f: &mut dyn FnMut()| -> f64 {
        let times = (0..reps)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        median(times)
    };
    let observations = |b: usize, rng: &mut rand_pcg::Pcg64| -> Vec<f32> {
        (0..b * spec.obs_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect()
    };
    let batch = |mb: usize, rng: &mut rand_pcg::Pcg64| {
        let n = mb * 4;
        let a = spec.action_dim();
        Batch {
            obs_dim: spec.obs_dim,
            action_dim: a,
            obs: observations(n, rng),
            actions: (0..n * a).map(|_| rng.random_range(-1.0..1.0)).collect(),
            log_probs: vec![-3.0; n],
            advantages: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
            returns: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
            ..Batch::default()
        }
    };
    let cfg = |mb: usize| PpoConfig {
        epochs: 1,
        minibatch: mb,
        ..PpoConfig::default()
    };
    // SB3's defaults: no entropy bonus, advantages normalised.
    let objective = SharedSettings {
        lambda2: 0.0,
        normalize_advantages: true,
        max_grad_norm: 0.5,
    };
    let mut rows: Vec<(String, Vec<f64>)> = Vec::new();

    // The hand-written path: what pofd acts and trains with.
    let mut row = Vec::new();
    let mut decision = Decision::default();
    for b in [1usize, 8, 64] {
        let obs = observations(b, &mut rng);
        row.push(time_us(reps, &mut || {
            agent.decide(&obs, false, &mut rng.clone(), &mut decision);
            agent.value_into(&obs, &mut decision);
        }));
    }
    for mb in [64usize, 2048] {
        let (batch, cfg) = (batch(mb, &mut rng), cfg(mb));
        let (mut net, mut optim) = (agent.clone(), Adam::default());
        let reps = (reps / 20).max(2);
        let per_update = time_us(reps, &mut || {
            ppo::update(
                &mut net,
                &mut optim,
                &batch,
                &cfg,
                objective,
                3e-4,
                &mut rng.clone(),
            );
        });
        row.push(per_update / 4.0);
    }
    rows.push(("hand-written".into(), row));

    // The same network and loss in burn (autodiff, burn's Adam) on each backend.
    for backend in [Backend::Flex, Backend::Ndarray] {
        let mut row = Vec::new();
        let device = backend.device();
        let net = agent.to_net(&device);
        for b in [1usize, 8, 64] {
            let obs = observations(b, &mut rng);
            row.push(time_us(reps, &mut || {
                let x = Tensor::from_data(TensorData::new(obs.clone(), [b, spec.obs_dim]), &device);
                let (out, value) = net.forward(x.clone(), x);
                std::hint::black_box((out.into_data(), value.into_data()));
            }));
        }
        let ad = backend.autodiff_device();
        for mb in [64usize, 2048] {
            let (batch, cfg) = (batch(mb, &mut rng), cfg(mb));
            let idx: Vec<usize> = (0..mb).collect();
            let minibatch = update::gather(&batch, agent.kind, &idx, true, &ad);
            let mut net = Some(agent.to_net(&ad));
            let mut optim = AdamConfig::new().with_epsilon(1e-5).init();
            let reps = (reps / 20).max(2);
            row.push(time_us(reps, &mut || {
                let n = net.take().expect("net");
                let loss = ppo::reference_loss(&n, agent.kind, &minibatch, &cfg, objective.lambda2);
                let grads = GradientsParams::from_grads(loss.backward(), &n);
                net = Some(optim.step(3e-4, n, grads));
            }));
        }
        rows.push((format!("burn {backend}"), row));
    }
    Ok(rows)
}
