//! The off-policy state as bytes, the off-policy section of a checkpoint: the online and
//! target networks, Adam, the gradient steps taken and owed, and the whole replay memory
//! with its priorities, so that a resumed run draws from the memory it left. Not kept: the
//! transitions still waiting for their n-step windows when the checkpoint was written (at
//! most n - 1 steps per env), which the actors' restarted streams drop anyway.
//!
//! Layout (little endian): `b"POFDOFFP"`, format u16, parameters u64 then online and target
//! f32 each, Adam's bytes (length u64), updates u64, owed f64, then the memory: obs_dim u32,
//! action_dim u32, rows u64, demo rows u64, next u64, max priority f64, then per column
//! its values, then each row's priority f64.

use super::OffPolicy;
use super::replay::Transitions;
use crate::Error;
use crate::adam::Adam;

const MAGIC: &[u8; 8] = b"POFDOFFP";
const FORMAT: u16 = 1;

fn put_f32s(b: &mut Vec<u8>, v: &[f32]) {
    v.iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], Error> {
        let s = self
            .b
            .get(self.at..self.at + n)
            .ok_or_else(|| bad(format!("truncated at byte {}", self.at)))?;
        self.at += n;
        Ok(s)
    }
    fn u64(&mut self) -> Result<u64, Error> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    fn f64(&mut self) -> Result<f64, Error> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    fn len(&mut self, limit: usize, what: &str) -> Result<usize, Error> {
        let n = self.u64()? as usize;
        if n > limit {
            return Err(bad(format!(
                "{what} {n} is more than the {limit} this run allows"
            )));
        }
        Ok(n)
    }
    fn f32s(&mut self, n: usize) -> Result<Vec<f32>, Error> {
        let raw = self.take(4 * n)?;
        let v: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect();
        if v.iter().any(|x| !x.is_finite()) {
            return Err(bad("a non-finite value".into()));
        }
        Ok(v)
    }
    fn bools(&mut self, n: usize) -> Result<Vec<bool>, Error> {
        Ok(self.take(n)?.iter().map(|&x| x != 0).collect())
    }
}

fn bad(why: String) -> Error {
    Error::Config(format!("the checkpoint's off-policy state: {why}"))
}

impl OffPolicy {
    pub fn to_bytes(&self) -> Vec<u8> {
        let d = &self.dqfd;
        let mut b = Vec::new();
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&FORMAT.to_le_bytes());
        b.extend_from_slice(&(d.online.len() as u64).to_le_bytes());
        put_f32s(&mut b, &d.online);
        put_f32s(&mut b, &d.target);
        let adam = d.adam.to_bytes();
        b.extend_from_slice(&(adam.len() as u64).to_le_bytes());
        b.extend_from_slice(&adam);
        b.extend_from_slice(&d.updates.to_le_bytes());
        b.extend_from_slice(&self.owed.to_le_bytes());
        let r = &d.replay;
        let m = &r.memory;
        b.extend_from_slice(&(m.obs_dim as u32).to_le_bytes());
        b.extend_from_slice(&(m.action_dim as u32).to_le_bytes());
        for n in [m.len(), r.demo_len, r.next] {
            b.extend_from_slice(&(n as u64).to_le_bytes());
        }
        b.extend_from_slice(&r.max_priority.to_le_bytes());
        for column in [
            &m.obs,
            &m.actions,
            &m.rewards,
            &m.next_obs,
            &m.n_returns,
            &m.n_obs,
        ] {
            put_f32s(&mut b, column);
        }
        m.n_steps
            .iter()
            .for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
        for flags in [&m.terminal, &m.n_terminal] {
            b.extend(flags.iter().map(|&x| u8::from(x)));
        }
        for row in 0..m.len() {
            b.extend_from_slice(&r.tree.get(row).to_le_bytes());
        }
        b
    }

    /// Restores what [`OffPolicy::to_bytes`] wrote into this fresh state (of the same
    /// configuration: the shapes are checked against it).
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), Error> {
        if bytes.len() < 10 || &bytes[..8] != MAGIC {
            return Err(bad("not an off-policy state (bad magic)".into()));
        }
        let format = u16::from_le_bytes([bytes[8], bytes[9]]);
        if format != FORMAT {
            return Err(bad(format!("format {format}, this pofd reads {FORMAT}")));
        }
        let mut r = Reader { b: bytes, at: 10 };
        let d = &mut self.dqfd;
        let params = d.param_count();
        let n = r.len(params, "parameters")?;
        if n != params {
            return Err(bad(format!(
                "a Q-network of {n} parameters, the config's has {params} (policy.hidden must be as it was)"
            )));
        }
        let (online, target) = (r.f32s(n)?, r.f32s(n)?);
        let adam_len = r.len(bytes.len(), "Adam's bytes")?;
        let adam = Adam::from_bytes(r.take(adam_len)?, n)?;
        let (updates, owed) = (r.u64()?, r.f64()?);
        let replay = &mut d.replay;
        let dims = r.take(8)?;
        let obs_dim = u32::from_le_bytes(dims[..4].try_into().expect("4 bytes")) as usize;
        let action_dim = u32::from_le_bytes(dims[4..].try_into().expect("4 bytes")) as usize;
        let m = &replay.memory;
        if (obs_dim, action_dim) != (m.obs_dim, m.action_dim) {
            return Err(bad(format!(
                "transitions of obs {obs_dim} / actions {action_dim}, the env's are {} / {}",
                m.obs_dim, m.action_dim
            )));
        }
        let rows = r.len(replay.capacity, "rows")?;
        let demo_len = r.len(rows, "demonstration rows")?;
        if demo_len != replay.demo_len {
            return Err(bad(format!(
                "{demo_len} demonstration transitions, this run's demonstration gives {}",
                replay.demo_len
            )));
        }
        let next = r.len(replay.capacity, "next row")?;
        let max_priority = r.f64()?;
        let (o, a) = (rows * obs_dim, rows * action_dim);
        let mut t = Transitions::new(obs_dim, action_dim);
        t.obs = r.f32s(o)?;
        t.actions = r.f32s(a)?;
        t.rewards = r.f32s(rows)?;
        t.next_obs = r.f32s(o)?;
        t.n_returns = r.f32s(rows)?;
        t.n_obs = r.f32s(o)?;
        t.n_steps = r
            .take(4 * rows)?
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect();
        t.terminal = r.bools(rows)?;
        t.n_terminal = r.bools(rows)?;
        let priorities = (0..rows).map(|_| r.f64()).collect::<Result<Vec<_>, _>>()?;
        if r.at != bytes.len() {
            return Err(bad(format!("{} trailing bytes", bytes.len() - r.at)));
        }
        if priorities.iter().any(|p| !(p.is_finite() && *p >= 0.0)) || !max_priority.is_finite() {
            return Err(bad("a priority that is not a non-negative number".into()));
        }
        replay.memory = t;
        replay.next = next.max(demo_len);
        replay.max_priority = max_priority;
        for (row, p) in priorities.into_iter().enumerate() {
            replay.tree.set(row, p);
        }
        (d.online, d.target, d.adam, d.updates) = (online, target, adam, updates);
        self.owed = owed;
        Ok(())
    }
}
