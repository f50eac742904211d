//! The chunk's wire format: the bytes that cross shared memory (and later gRPC) from an actor
//! to the learner. A fixed header (magic, format, run id, env id, the sparse reward that paid
//! it, actor, sequence, policy version, sizes) then the columns, little-endian. Decoding never trusts the sender: every
//! length is bounds-checked against the header and the buffer, the header's sizes against
//! [`MAX_CHUNK_BYTES`], and the result goes through [`Chunk::validate`].

use crate::Error;
use crate::chunk::{Chunk, EpisodeStats};
use crate::normalizer::RunningMoments;

const MAGIC: &[u8; 8] = b"POFDCHNK";
const FORMAT: u16 = 3;
/// Most entries of the sparse reward's state per step.
pub const MAX_REWARD_STATE_DIM: usize = 1;
/// Largest chunk accepted (64 MiB).
pub const MAX_CHUNK_BYTES: usize = 64 << 20;
/// Longest run id.
pub const MAX_RUN_ID: usize = 64;

/// Who sent a chunk, for whom, paid by what: the learner refuses chunks of another run or
/// env, and chunks whose sparse column another reward paid.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkHeader {
    pub run_id: String,
    pub env_id: String,
    /// The sparse reward of the chunk's sparse column, as `SparseSpec` prints it; None for a
    /// chunk without one (a dense run's).
    pub sparse: Option<String>,
}

/// Encoded size of a chunk, to size shared-memory segments.
pub fn encoded_len(steps: usize, num_envs: usize, obs_dim: usize, action_dim: usize) -> usize {
    let n = steps * num_envs;
    // Header, columns (f32 x (obs + action + 5 + sparse + reward state) + 2 bools per step),
    // the env tail values, final obs of at most every step, moments, episodes of at most
    // every step.
    256 + 2 * MAX_RUN_ID
        + n * 4 * (obs_dim + action_dim + 6 + MAX_REWARD_STATE_DIM)
        + 2 * n
        + num_envs * 4
        + n * obs_dim * 4
        + 8 * (1 + 2 * obs_dim)
        + n * 24
}

struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: usize) {
        self.0.extend_from_slice(&(v as u32).to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len());
        self.0.extend_from_slice(s.as_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }
    fn bools(&mut self, v: &[bool]) {
        self.0.extend(v.iter().map(|&b| u8::from(b)));
    }
}

/// Encodes a chunk for `header`'s run and env.
pub fn encode(header: &ChunkHeader, c: &Chunk) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(encoded_len(
        c.steps,
        c.num_envs,
        c.obs_dim,
        c.action_dim,
    )));
    w.0.extend_from_slice(MAGIC);
    w.0.extend_from_slice(&FORMAT.to_le_bytes());
    w.str(&header.run_id);
    w.str(&header.env_id);
    w.str(header.sparse.as_deref().unwrap_or(""));
    w.u32(c.actor_id as usize);
    w.u64(c.sequence);
    w.u64(c.policy_version);
    for v in [c.steps, c.num_envs, c.obs_dim, c.action_dim] {
        w.u32(v);
    }
    w.u8(u8::from(c.sparse_rewards.is_some()));
    w.u8(c.reward_state_dim as u8);
    w.u32(c.final_obs.len() / c.obs_dim.max(1));
    w.u32(c.episodes.len());
    for col in [
        &c.obs,
        &c.actions,
        &c.log_probs,
        &c.values,
        &c.dense_rewards,
    ] {
        w.f32s(col);
    }
    if let Some(s) = &c.sparse_rewards {
        w.f32s(s);
    }
    w.f32s(&c.reward_states);
    w.bools(&c.terminated);
    w.bools(&c.truncated);
    w.f32s(&c.bootstrap_values);
    w.f32s(&c.final_obs);
    w.f32s(&c.last_values);
    w.f64(c.obs_moments.count);
    w.f64s(&c.obs_moments.mean);
    w.f64s(&c.obs_moments.var);
    for e in &c.episodes {
        w.f64(e.dense_return);
        w.f64(e.sparse_return.unwrap_or(f64::NAN));
        w.u64(e.length as u64);
    }
    w.0
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

fn bad(msg: String) -> Error {
    Error::Chunk(msg)
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], Error> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| {
            bad(format!(
                "truncated: {what} needs {n} bytes at offset {}, the message has {}",
                self.at,
                self.bytes.len()
            ))
        })?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self, what: &str) -> Result<u8, Error> {
        Ok(self.take(1, what)?[0])
    }
    fn u32(&mut self, what: &str) -> Result<usize, Error> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize)
    }
    fn u64(&mut self, what: &str) -> Result<u64, Error> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
    fn f64(&mut self, what: &str) -> Result<f64, Error> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    fn str(&mut self, what: &str) -> Result<String, Error> {
        let n = self.u32(what)?;
        if n > MAX_RUN_ID {
            return Err(bad(format!("{what} is {n} bytes, at most {MAX_RUN_ID}")));
        }
        String::from_utf8(self.take(n, what)?.to_vec())
            .map_err(|_| bad(format!("{what} is not UTF-8")))
    }
    fn f32s(&mut self, n: usize, what: &str) -> Result<Vec<f32>, Error> {
        let b = self.take(n.saturating_mul(4), what)?;
        Ok(b.chunks_exact(4)
            .map(|x| f32::from_le_bytes(x.try_into().expect("4 bytes")))
            .collect())
    }
    fn f64s(&mut self, n: usize, what: &str) -> Result<Vec<f64>, Error> {
        (0..n).map(|_| self.f64(what)).collect()
    }
    fn bools(&mut self, n: usize, what: &str) -> Result<Vec<bool>, Error> {
        let b = self.take(n, what)?;
        b.iter()
            .map(|&x| match x {
                0 => Ok(false),
                1 => Ok(true),
                _ => Err(bad(format!("{what} holds {x}, not 0 or 1"))),
            })
            .collect()
    }
}

/// Decodes and validates a chunk; the error says what is wrong.
pub fn decode(bytes: &[u8]) -> Result<(ChunkHeader, Chunk), Error> {
    if bytes.len() > MAX_CHUNK_BYTES {
        return Err(bad(format!(
            "{} bytes, over the limit of {MAX_CHUNK_BYTES}",
            bytes.len()
        )));
    }
    let mut r = Reader { bytes, at: 0 };
    if r.take(8, "magic")? != MAGIC {
        return Err(bad("not a pofd chunk (bad magic)".into()));
    }
    let format = u16::from_le_bytes(r.take(2, "format")?.try_into().expect("2 bytes"));
    if format != FORMAT {
        return Err(bad(format!(
            "chunk format {format}, this pofd reads {FORMAT}"
        )));
    }
    let header = ChunkHeader {
        run_id: r.str("run id")?,
        env_id: r.str("env id")?,
        sparse: Some(r.str("sparse reward")?).filter(|s| !s.is_empty()),
    };
    let actor_id = r.u32("actor id")? as u32;
    let sequence = r.u64("sequence")?;
    let policy_version = r.u64("policy version")?;
    let (steps, num_envs, obs_dim, action_dim) = (
        r.u32("steps")?,
        r.u32("envs")?,
        r.u32("obs_dim")?,
        r.u32("action_dim")?,
    );
    // Each size alone is bounded first, so the product below cannot overflow.
    let small = [steps, num_envs, obs_dim, action_dim]
        .iter()
        .all(|&v| v <= MAX_CHUNK_BYTES);
    if !small
        || encoded_len(steps, num_envs, obs_dim, action_dim) > 2 * MAX_CHUNK_BYTES
        || obs_dim == 0
        || action_dim == 0
    {
        return Err(bad(format!(
            "header of {steps} steps x {num_envs} envs, obs {obs_dim}, actions {action_dim} is \
             not a chunk this pofd accepts"
        )));
    }
    let n = steps * num_envs;
    let sparse = match r.u8("sparse flag")? {
        0 => false,
        1 => true,
        x => return Err(bad(format!("sparse flag is {x}, not 0 or 1"))),
    };
    if sparse != header.sparse.is_some() {
        return Err(bad(match &header.sparse {
            Some(spec) => {
                format!("the header names the sparse reward {spec} but no column follows")
            }
            None => "a sparse column that names no sparse reward".into(),
        }));
    }
    let reward_state_dim = usize::from(r.u8("reward state size")?);
    if reward_state_dim > MAX_REWARD_STATE_DIM {
        return Err(bad(format!(
            "reward state of {reward_state_dim} entries, at most {MAX_REWARD_STATE_DIM}"
        )));
    }
    let ended = r.u32("final obs count")?;
    let episodes = r.u32("episode count")?;
    if ended > n || episodes > n {
        return Err(bad(format!(
            "{ended} ended steps and {episodes} episodes in a chunk of {n} steps"
        )));
    }
    let obs = r.f32s(n * obs_dim, "obs")?;
    let actions = r.f32s(n * action_dim, "actions")?;
    let log_probs = r.f32s(n, "log_probs")?;
    let values = r.f32s(n, "values")?;
    let dense_rewards = r.f32s(n, "dense_rewards")?;
    let sparse_rewards = if sparse {
        Some(r.f32s(n, "sparse_rewards")?)
    } else {
        None
    };
    let reward_states = r.f32s(n * reward_state_dim, "reward_states")?;
    let terminated = r.bools(n, "terminated")?;
    let truncated = r.bools(n, "truncated")?;
    let bootstrap_values = r.f32s(n, "bootstrap_values")?;
    let final_obs = r.f32s(ended * obs_dim, "final_obs")?;
    let last_values = r.f32s(num_envs, "last_values")?;
    let obs_moments = RunningMoments {
        count: r.f64("obs_moments")?,
        mean: r.f64s(obs_dim, "obs_moments")?,
        var: r.f64s(obs_dim, "obs_moments")?,
    };
    let mut eps = Vec::with_capacity(episodes);
    for _ in 0..episodes {
        let dense_return = r.f64("episodes")?;
        let sparse_return = r.f64("episodes")?;
        let length = r.u64("episodes")? as usize;
        eps.push(EpisodeStats {
            dense_return,
            sparse_return: (!sparse_return.is_nan()).then_some(sparse_return),
            length,
        });
    }
    if r.at != bytes.len() {
        return Err(bad(format!(
            "{} bytes after the end of the chunk",
            bytes.len() - r.at
        )));
    }
    let finite = obs_moments.count.is_finite()
        && obs_moments
            .mean
            .iter()
            .chain(&obs_moments.var)
            .all(|x| x.is_finite())
        && eps.iter().all(|e| e.dense_return.is_finite());
    if !finite {
        return Err(bad("obs_moments or an episode return is not finite".into()));
    }
    let chunk = Chunk {
        actor_id,
        sequence,
        policy_version,
        steps,
        num_envs,
        obs_dim,
        action_dim,
        obs,
        actions,
        log_probs,
        values,
        dense_rewards,
        sparse_rewards,
        reward_state_dim,
        reward_states,
        terminated,
        truncated,
        bootstrap_values,
        final_obs,
        last_values,
        obs_moments,
        episodes: eps,
    };
    chunk.validate()?;
    Ok((header, chunk))
}

#[cfg(test)]
mod tests {
    use super::*;

    pub fn sample_chunk() -> Chunk {
        let (t, e, d, a) = (3, 2, 4, 1);
        let n = t * e;
        let mut moments = RunningMoments::new(d);
        moments.update(&(0..n * d).map(|i| i as f64).collect::<Vec<_>>());
        let mut terminated = vec![false; n];
        terminated[3] = true;
        Chunk {
            actor_id: 7,
            sequence: 42,
            policy_version: 9,
            steps: t,
            num_envs: e,
            obs_dim: d,
            action_dim: a,
            obs: (0..n * d).map(|i| i as f32 * 0.5).collect(),
            actions: vec![1.0, 0.0, 1.0, 1.0, 0.0, 0.0],
            log_probs: vec![-0.7; n],
            values: vec![0.25; n],
            dense_rewards: vec![1.0; n],
            sparse_rewards: Some(vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0]),
            reward_state_dim: 1,
            reward_states: vec![1.0, 0.75, 0.5, 0.25, 1.0, 0.125],
            terminated,
            truncated: vec![false; n],
            bootstrap_values: vec![0.0; n],
            final_obs: vec![0.1, 0.2, 0.3, 0.4],
            last_values: vec![0.5, 0.6],
            obs_moments: moments,
            episodes: vec![EpisodeStats {
                dense_return: 12.0,
                sparse_return: Some(1.0),
                length: 12,
            }],
        }
    }

    fn header() -> ChunkHeader {
        ChunkHeader {
            run_id: "run-1".into(),
            env_id: "CartPole-v1".into(),
            sparse: Some("survival:200".into()),
        }
    }

    #[test]
    fn a_chunk_round_trips_bit_exactly() {
        let c = sample_chunk();
        let bytes = encode(&header(), &c);
        assert!(bytes.len() <= encoded_len(3, 2, 4, 1));
        let (h, back) = decode(&bytes).unwrap();
        assert_eq!(h, header());
        assert_eq!(back, c);
    }

    #[test]
    fn every_truncation_and_corruption_is_an_error_not_a_panic() {
        let bytes = encode(&header(), &sample_chunk());
        for cut in 0..bytes.len() {
            assert!(decode(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(
            decode(&longer)
                .unwrap_err()
                .to_string()
                .contains("after the end")
        );
        // Flip every byte in turn: either a clean error or a chunk that still validates.
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0xff;
            if let Ok((_, c)) = decode(&b) {
                c.validate().unwrap();
            }
        }
        let mut nan = sample_chunk();
        nan.values[2] = f32::NAN;
        let err = decode(&encode(&header(), &nan)).unwrap_err().to_string();
        assert!(err.contains("values"), "{err}");
        let mut huge = bytes.clone();
        // steps field: after magic 8 + format 2 + run id 4+5 + env id 4+11 + sparse 4+12 +
        // actor 4 + seq 8 + version 8.
        let at = 8 + 2 + 9 + 15 + 16 + 4 + 8 + 8;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(
            decode(&huge)
                .unwrap_err()
                .to_string()
                .contains("not a chunk")
        );
    }

    #[test]
    fn a_sparse_column_and_the_reward_that_paid_it_come_together() {
        let unnamed = ChunkHeader {
            sparse: None,
            ..header()
        };
        let err = decode(&encode(&unnamed, &sample_chunk())).unwrap_err();
        assert!(err.to_string().contains("names no sparse reward"), "{err}");
        let dense = Chunk {
            sparse_rewards: None,
            ..sample_chunk()
        };
        let err = decode(&encode(&header(), &dense)).unwrap_err();
        assert!(err.to_string().contains("survival:200"), "{err}");
        let (h, back) = decode(&encode(&unnamed, &dense)).unwrap();
        assert_eq!((h.sparse, back), (None, dense));
    }
}
