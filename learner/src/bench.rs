//! `pofd bench backends`: what the hand-written policy paths save over burn, measured in one
//! run on the same network and loss.

use std::time::Instant;

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Tensor, TensorData};
use pofd_core::Backend;
use pofd_core::policy::mlp::Mlp;
use pofd_core::policy::{ActionKind, Agent, Decision, PolicyConfig};
use pofd_core::stats::median;
use pofd_discriminator::model::Discriminator;
use pofd_discriminator::{self as discriminator, DiscriminatorConfig, DiscriminatorTrainer};
use rand::{Rng, SeedableRng};

use pofd_core::adam::Adam;

use crate::Error;
use crate::config::PpoConfig;
use crate::ppo;
use crate::update::{self, Batch, SharedSettings};
use pofd_core::threads::Threads;

/// Medians over `reps` of the hand-written inference, PPO step and discriminator step against
/// the same network and loss in burn (flex, ndarray), on `env`'s networks: one row per path,
/// microseconds for inference of 1, 8 and 64 observations, a PPO minibatch step of 64 and
/// 2048, and D's step on 256 pairs with the gradient penalty.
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
                &Threads::new(1).expect("one thread"),
            );
        });
        row.push(per_update / 4.0);
    }
    // D's Adam step as the sparse MuJoCo presets take it: 256 pairs, the gradient penalty on.
    let d_config = DiscriminatorConfig {
        gradient_penalty: 0.1,
        ..DiscriminatorConfig::default()
    };
    let d_kind = ActionKind::of(spec);
    let d_shape = discriminator::model::shape(spec.obs_dim, d_kind, &d_config);
    let d_rows: Vec<f32> = (0..d_config.minibatch * d_shape.0[0])
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let d_labels: Vec<f32> = (0..d_config.minibatch).map(|i| (i % 2) as f32).collect();
    let mut d = DiscriminatorTrainer::new(
        spec.obs_dim,
        d_kind,
        d_config.clone(),
        &Backend::Flex.device(),
    );
    row.push(time_us((reps / 20).max(2), &mut || {
        std::hint::black_box(d.step(&d_rows, &d_labels));
    }));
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
        let mut d = Some(Discriminator::new(&d_shape, &ad));
        let mut optim = AdamConfig::new().init();
        row.push(time_us((reps / 20).max(2), &mut || {
            let n = d.take().expect("D");
            let loss = n.reference_loss(&d_rows, &d_labels, d_config.gradient_penalty);
            let grads = GradientsParams::from_grads(loss.backward(), &n);
            d = Some(optim.step(d_config.lr, n, grads));
        }));
        rows.push((format!("burn {backend}"), row));
    }
    Ok(rows)
}

/// The hand-written DDPGfD gradient step against the same step in burn (autodiff, burn's
/// Adam; flex and ndarray), one row per path with its median microseconds per step in each
/// round: steps of `minibatch` transitions drawn from a prioritised memory of random
/// `env`-shaped transitions, actor and critic `hidden` wide, the default `[ddpgfd]` loss
/// (1-step and n-step targets from the target networks, L2, importance weights, soft target
/// updates, the priorities written back). Every path takes `reps` warm-up steps, then each
/// round times `reps` steps of every path in turn, so that a busy moment of the machine
/// lands on all of a round's rows alike.
pub fn ddpg_steps(
    env: &str,
    hidden: &[usize],
    minibatch: usize,
    reps: usize,
    rounds: usize,
) -> Result<Vec<(String, Vec<f64>)>, Error> {
    use crate::off_policy::config::DdpgfdConfig;
    use crate::off_policy::ddpgfd::Ddpgfd;
    use crate::off_policy::replay::{Replay, Transitions};

    if reps == 0 || minibatch == 0 || rounds == 0 {
        return Err(Error::Config(
            "--reps, --rounds and the minibatch must be at least 1".into(),
        ));
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    let (memory, low, high) = random_memory(env, "DDPGfD", &mut rng)?;
    let (o, a) = (memory.obs_dim, memory.action_dim);
    let config = DdpgfdConfig {
        minibatch,
        ..DdpgfdConfig::default()
    };
    let gamma = 0.99;
    let mut replay = Replay::new(Transitions::new(o, a), 20_000, 0.4, 1e-3, 1.0)?;
    replay.extend(&memory);
    let device = Backend::Flex.device();
    let ddpg = Ddpgfd::new(o, (a, low, high), hidden, gamma, config.clone(), &device);
    let actor_sizes: Vec<usize> = [o].iter().chain(hidden).chain(&[a]).copied().collect();
    let critic_sizes: Vec<usize> = [o + a].iter().chain(hidden).chain(&[1]).copied().collect();
    let mut paths: Vec<(String, Box<dyn FnMut()>)> = Vec::new();
    for backend in [Backend::Flex, Backend::Ndarray] {
        let ad = backend.autodiff_device();
        let (mut replay, mut rng) = (replay.clone(), rng.clone());
        let mut actor = Some(Mlp::from_flat(&ddpg.actor, &actor_sizes, &ad));
        let mut critic = Some(Mlp::from_flat(&ddpg.critics[0], &critic_sizes, &ad));
        let mut actor_target = Mlp::from_flat(&ddpg.actor, &actor_sizes, &ad).no_grad();
        let mut critic_target = Mlp::from_flat(&ddpg.critics[0], &critic_sizes, &ad).no_grad();
        let mut actor_adam = AdamConfig::new().init();
        let mut critic_adam = AdamConfig::new().init();
        let config = config.clone();
        let (centre, half) = (0.5 * (low + high), 0.5 * (high - low));
        paths.push((
            format!("burn {backend}"),
            Box::new(move || {
                let tensor = |v: Vec<f32>, cols: usize| {
                    let rows = v.len() / cols;
                    Tensor::<2>::from_data(TensorData::new(v, [rows, cols]), &ad)
                };
                let flags = |v: &[bool]| v.iter().map(|&t| f32::from(u8::from(!t))).collect();
                let l2 = |mlp: &Mlp| {
                    let mut sum = tensor(vec![0.0], 1).sum();
                    for layer in &mlp.layers {
                        let bias = layer.bias.as_ref().expect("a bias").val();
                        sum = sum
                            + layer.weight.val().powf_scalar(2.0).sum()
                            + bias.powf_scalar(2.0).sum();
                    }
                    sum.mul_scalar(config.l2)
                };
                let draw = replay.sample(minibatch, 0.6, &mut rng);
                let t = &draw.transitions;
                let obs = tensor(t.obs.clone(), o);
                let normalised = t
                    .actions
                    .iter()
                    .map(|&x| ((f64::from(x) - centre) / half) as f32);
                let actions = tensor(normalised.collect(), a);
                let bootstrap = |next: &[f32]| {
                    let next = tensor(next.to_vec(), o);
                    let pi = actor_target.forward(next.clone()).tanh();
                    critic_target.forward(Tensor::cat(vec![next, pi], 1))
                };
                let y1 = tensor(t.rewards.clone(), 1)
                    + bootstrap(&t.next_obs).mul_scalar(gamma) * tensor(flags(&t.terminal), 1);
                let discount = t.n_steps.iter().map(|&m| gamma.powi(m as i32) as f32);
                let yn = tensor(t.n_returns.clone(), 1)
                    + bootstrap(&t.n_obs)
                        * tensor(discount.collect(), 1)
                        * tensor(flags(&t.n_terminal), 1);
                let (y1, yn) = (y1.detach(), yn.detach());
                let c = critic.take().expect("critic");
                let q = c.forward(Tensor::cat(vec![obs.clone(), actions], 1));
                let td = y1 - q.clone();
                let per_row = (td.clone().powf_scalar(2.0)
                    + (yn - q).powf_scalar(2.0).mul_scalar(config.lambda_n))
                .mul_scalar(0.5);
                let loss = (per_row * tensor(draw.weights.clone(), 1)).mean() + l2(&c);
                let grads = GradientsParams::from_grads(loss.backward(), &c);
                let c = critic_adam.step(config.critic_lr, c, grads);
                let pi_net = actor.take().expect("actor");
                let pi = pi_net.forward(obs.clone()).tanh();
                let loss = c.forward(Tensor::cat(vec![obs, pi], 1)).mean().neg() + l2(&pi_net);
                let grads = GradientsParams::from_grads(loss.backward(), &pi_net);
                let pi_net = actor_adam.step(config.actor_lr, pi_net, grads);
                actor_target = soft_update(&actor_target, &pi_net, config.tau);
                critic_target = soft_update(&critic_target, &c, config.tau);
                let td: Vec<f32> = td.into_data().try_to_vec().expect("f32");
                replay.update_priorities(&draw.rows, &td);
                (actor, critic) = (Some(pi_net), Some(c));
            }),
        ));
    }
    let mut ddpg = ddpg;
    paths.insert(
        0,
        (
            "hand-written".into(),
            Box::new(move || {
                ddpg.train_step(&mut replay, 0.6, &mut rng)
                    .expect("a finite step");
            }),
        ),
    );
    Ok(interleaved(paths, reps, rounds))
}

/// RLPD's critic ensemble step hand-written against the same step in burn (autodiff,
/// `nn::Linear` and `nn::LayerNorm`, burn's Adam; flex and ndarray), one row per path with its
/// median microseconds per step in each round: each of `critics` LayerNorm critics, `hidden`
/// wide, takes one gradient step of the squared TD error on the same uniform draw of
/// `minibatch` random `env`-shaped transitions towards the same fixed targets, then its
/// target network moves softly. The targets' own cost (the actor's draw and the target
/// critics' minimum) is left out of both paths. Rounds interleave the paths, as
/// [`ddpg_steps`] does.
pub fn critic_ensemble_steps(
    env: &str,
    hidden: &[usize],
    critics: usize,
    minibatch: usize,
    reps: usize,
    rounds: usize,
) -> Result<Vec<(String, Vec<f64>)>, Error> {
    use crate::off_policy::config::{ReplayConfig, RlpdConfig, SacConfig};
    use crate::off_policy::ddpgfd::{Targets, join, normalise};
    use crate::off_policy::replay::{Replay, Transitions};
    use crate::off_policy::sac::Sac;
    use burn::nn::{LayerNormConfig, LinearConfig};

    if reps == 0 || minibatch == 0 || rounds == 0 || critics == 0 {
        return Err(Error::Config(
            "--reps, --rounds, the minibatch and the critics must be at least 1".into(),
        ));
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    // The critic steps read only the draw's states and actions: the targets are fixed.
    let (memory, low, high) = random_memory(env, "RLPD", &mut rng)?;
    let (o, a) = (memory.obs_dim, memory.action_dim);
    let mut replay = Replay::new(Transitions::new(o, a), 20_000, 0.0, 1e-3, 1.0)?;
    replay.extend(&memory);
    let sac = SacConfig {
        minibatch,
        ..SacConfig::default()
    };
    let rlpd = RlpdConfig {
        critics,
        target_subset: critics.min(2),
        ..RlpdConfig::default()
    };
    let settings = sac.check(Some(&rlpd), &ReplayConfig::default())?;
    let (tau, lr) = (settings.sac.tau, settings.sac.critic_lr);
    let targets = Targets {
        one: (0..minibatch)
            .map(|_| rng.random_range(-5.0..5.0))
            .collect(),
        n: Vec::new(),
    };
    let device = Backend::Flex.device();
    let hand = Sac::new(o, (a, low, high), hidden, 0.99, settings, &device);
    let sizes: Vec<usize> = [o + a].iter().chain(hidden).chain(&[1]).copied().collect();
    let mut paths: Vec<(String, Box<dyn FnMut()>)> = Vec::new();
    for backend in [Backend::Flex, Backend::Ndarray] {
        let ad = backend.autodiff_device();
        let (replay, mut rng, targets) = (replay.clone(), rng.clone(), targets.clone());
        let critic = || NormedCritic {
            layers: sizes
                .windows(2)
                .map(|w| LinearConfig::new(w[0], w[1]).init(&ad))
                .collect(),
            norms: hidden
                .iter()
                .map(|&h| LayerNormConfig::new(h).with_epsilon(1e-6).init(&ad))
                .collect(),
        };
        let mut online: Vec<Option<NormedCritic>> = (0..critics).map(|_| Some(critic())).collect();
        // burn initialises parameters lazily and a clone shares the pending initialisation:
        // one pass first, so that the targets' no_grad leaves the online critics tracked.
        let probe = Tensor::<2>::zeros([1, o + a], &ad);
        online
            .iter()
            .flatten()
            .for_each(|c| drop(c.forward(probe.clone())));
        let mut target: Vec<NormedCritic> = online
            .iter()
            .map(|c| c.as_ref().expect("a critic").clone().no_grad())
            .collect();
        let mut adams: Vec<_> = (0..critics).map(|_| AdamConfig::new().init()).collect();
        let y = Tensor::<2>::from_data(TensorData::new(targets.one.clone(), [minibatch, 1]), &ad);
        let (mut actions, mut input) = (Vec::new(), Vec::new());
        paths.push((
            format!("burn {backend}"),
            Box::new(move || {
                let draw = replay.sample_uniform(minibatch, 0.0, &mut rng);
                let t = &draw.transitions;
                normalise(&t.actions, low, high, &mut actions);
                join(&t.obs, o, &actions, a, &mut input);
                let rows = TensorData::new(std::mem::take(&mut input), [minibatch, o + a]);
                let rows = Tensor::<2>::from_data(rows, &ad);
                for k in 0..critics {
                    let c = online[k].take().expect("a critic");
                    let td = c.forward(rows.clone()) - y.clone();
                    let loss = td.powf_scalar(2.0).mean().mul_scalar(0.5);
                    let grads = GradientsParams::from_grads(loss.backward(), &c);
                    let c = adams[k].step(lr, c, grads);
                    target[k] = target[k].soft_update(&c, tau);
                    online[k] = Some(c);
                }
            }),
        ));
    }
    let mut hand = hand;
    paths.insert(
        0,
        (
            "hand-written".into(),
            Box::new(move || {
                let draw = replay.sample_uniform(minibatch, 0.0, &mut rng);
                hand.critic_steps(&draw, &targets).expect("a finite step");
            }),
        ),
    );
    Ok(interleaved(paths, reps, rounds))
}

/// 10,000 random `env`-shaped transitions (n-step parts included) for the off-policy step
/// benches, and the env's action bounds; an env of discrete actions is refused in `method`'s
/// name.
fn random_memory(
    env: &str,
    method: &str,
    rng: &mut rand_pcg::Pcg64,
) -> Result<(crate::off_policy::replay::Transitions, f64, f64), Error> {
    use crate::off_policy::replay::{TransitionRef, Transitions};

    let spec = pofd_core::env::spec(env)?;
    let (o, a) = (spec.obs_dim, spec.action_dim());
    let pofd_core::ActionSpec::Box { low, high, .. } = spec.action else {
        return Err(Error::Config(format!(
            "{env} has discrete actions; {method} needs continuous ones"
        )));
    };
    let mut memory = Transitions::new(o, a);
    for _ in 0..10_000 {
        let obs: Vec<f32> = (0..o).map(|_| rng.random_range(-1.0..1.0)).collect();
        let next: Vec<f32> = (0..o).map(|_| rng.random_range(-1.0..1.0)).collect();
        let action: Vec<f32> = (0..a).map(|_| rng.random_range(low..high) as f32).collect();
        memory.push(TransitionRef {
            obs: &obs,
            action: &action,
            reward: rng.random_range(-1.0..1.0),
            next_obs: &next,
            terminal: rng.random_bool(0.01),
            n_return: rng.random_range(-5.0..5.0),
            n_obs: &next,
            n_steps: 10,
            n_terminal: rng.random_bool(0.05),
        });
    }
    Ok((memory, low, high))
}

/// Every path's `reps` warm-up steps, then `rounds` rounds timing `reps` steps of each path
/// in turn: per path, its name and each round's median microseconds.
fn interleaved(
    mut paths: Vec<(String, Box<dyn FnMut()>)>,
    reps: usize,
    rounds: usize,
) -> Vec<(String, Vec<f64>)> {
    for (_, step) in &mut paths {
        (0..reps).for_each(|_| step());
    }
    let mut times = vec![Vec::new(); paths.len()];
    for _ in 0..rounds {
        for ((_, step), round) in paths.iter_mut().zip(&mut times) {
            let each = (0..reps)
                .map(|_| {
                    let t = Instant::now();
                    step();
                    t.elapsed().as_secs_f64() * 1e6
                })
                .collect();
            round.push(median(each));
        }
    }
    paths.into_iter().map(|(name, _)| name).zip(times).collect()
}

/// RLPD's critic in burn's modules: a LayerNorm after each hidden affine map, then tanh.
#[derive(burn::module::Module, Debug)]
struct NormedCritic {
    layers: Vec<Linear>,
    norms: Vec<burn::nn::LayerNorm>,
}

impl NormedCritic {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut x = x;
        for (l, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if let Some(norm) = self.norms.get(l) {
                x = norm.forward(x).tanh();
            }
        }
        x
    }

    /// (1 - tau) self + tau online, outside the autodiff graph.
    fn soft_update(&self, online: &NormedCritic, tau: f64) -> NormedCritic {
        let mix = |t: Tensor<1>, o: Tensor<1>| {
            Param::from_tensor((t.mul_scalar(1.0 - tau) + o.mul_scalar(tau)).detach())
        };
        let norms = self
            .norms
            .iter()
            .zip(&online.norms)
            .map(|(t, o)| {
                let beta = |n: &burn::nn::LayerNorm| n.beta.as_ref().expect("a shift").val();
                let mut n = t.clone();
                n.gamma = mix(t.gamma.val(), o.gamma.val());
                n.beta = Some(mix(beta(t), beta(o)));
                n
            })
            .collect();
        let plain = soft_update(
            &Mlp {
                layers: self.layers.clone(),
            },
            &Mlp {
                layers: online.layers.clone(),
            },
            tau,
        );
        NormedCritic {
            layers: plain.layers,
            norms,
        }
        .no_grad()
    }
}

/// target <- (1 - tau) target + tau online, layer by layer, outside the autodiff graph.
fn soft_update(target: &Mlp, online: &Mlp, tau: f64) -> Mlp {
    fn mix<const D: usize>(t: Tensor<D>, o: Tensor<D>, tau: f64) -> Param<Tensor<D>> {
        Param::from_tensor((t.mul_scalar(1.0 - tau) + o.mul_scalar(tau)).detach())
    }
    let layers = target
        .layers
        .iter()
        .zip(&online.layers)
        .map(|(t, o)| {
            let bias = |l: &Linear| l.bias.as_ref().expect("a bias").val();
            Linear {
                weight: mix(t.weight.val(), o.weight.val(), tau),
                bias: Some(mix(bias(t), bias(o), tau)),
            }
        })
        .collect();
    Mlp { layers }.no_grad()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_critic_ensemble_paths_each_time_every_round_and_discrete_actions_are_refused() {
        let rows = critic_ensemble_steps("Hopper-v4", &[8], 2, 16, 1, 2).unwrap();
        let names: Vec<&str> = rows.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["hand-written", "burn flex", "burn ndarray"]);
        for (name, rounds) in &rows {
            assert_eq!(rounds.len(), 2, "{name}");
            assert!(rounds.iter().all(|&us| us > 0.0), "{name}: {rounds:?}");
        }
        let err = critic_ensemble_steps("CartPole-v1", &[8], 2, 16, 1, 1)
            .err()
            .unwrap();
        assert!(err.to_string().contains("discrete actions"), "{err}");
        let err = critic_ensemble_steps("Hopper-v4", &[8], 0, 16, 1, 1)
            .err()
            .unwrap();
        assert!(err.to_string().contains("at least 1"), "{err}");
    }
}
