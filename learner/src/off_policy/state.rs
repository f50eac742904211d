//! The off-policy state as bytes, the off-policy section of a checkpoint: the method's
//! networks and their targets, its Adam states, the gradient steps taken and owed, and the
//! whole replay memory with its priorities, so that a resumed run draws from the memory it
//! left. Not kept: the transitions still waiting for their n-step windows when the
//! checkpoint was written (at most n - 1 steps per env), which the actors' restarted streams
//! drop anyway.
//!
//! Layout (little endian), format 2: `b"POFDOFFP"`, format u16, networks u32 then each one's
//! length u64 and f32 values, optimisers u32 then each one's Adam bytes (length u64),
//! updates u64, owed f64, then the memory: obs_dim u32, action_dim u32, rows u64, demo rows
//! u64, next u64, max priority f64, then per column its values, then each row's priority
//! f64. Format 1 (DQfD only) held one length u64, the online and target networks, one Adam.

use super::OffPolicy;
use super::replay::Transitions;
use crate::Error;
use pofd_core::adam::Adam;
use pofd_core::le::{f32s, put_f32s};

const MAGIC: &[u8; 8] = b"POFDOFFP";
const FORMAT: u16 = 2;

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
    fn u32(&mut self) -> Result<u32, Error> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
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
        let v = f32s(self.take(4 * n)?);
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
        let mut b = Vec::new();
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&FORMAT.to_le_bytes());
        let parts = self.method.parts();
        b.extend_from_slice(&(parts.networks.len() as u32).to_le_bytes());
        for net in &parts.networks {
            b.extend_from_slice(&(net.len() as u64).to_le_bytes());
            put_f32s(&mut b, net);
        }
        b.extend_from_slice(&(parts.optimizers.len() as u32).to_le_bytes());
        for adam in &parts.optimizers {
            let adam = adam.to_bytes();
            b.extend_from_slice(&(adam.len() as u64).to_le_bytes());
            b.extend_from_slice(&adam);
        }
        b.extend_from_slice(&parts.updates.to_le_bytes());
        b.extend_from_slice(&self.owed.to_le_bytes());
        let r = &self.replay;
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
        if !(1..=FORMAT).contains(&format) {
            return Err(bad(format!(
                "format {format}, this pofd reads formats 1 to {FORMAT}"
            )));
        }
        let mut r = Reader { b: bytes, at: 10 };
        let parts = self.method.parts_mut();
        let want: Vec<usize> = parts.networks.iter().map(|n| n.len()).collect();
        let count = |r: &mut Reader, what: &str, want: usize| -> Result<usize, Error> {
            if format == 1 {
                return Ok(want); // DQfD's two networks and one Adam
            }
            let n = r.u32()? as usize;
            if n != want {
                return Err(bad(format!(
                    "{n} {what}, the config's method has {want} (the algo must be as it was)"
                )));
            }
            Ok(n)
        };
        let n_nets = count(&mut r, "networks", want.len())?;
        let first = if format == 1 {
            Some(r.len(want[0], "parameters")?)
        } else {
            None
        };
        let mut networks = Vec::with_capacity(n_nets);
        for &len in &want {
            let n = match first {
                Some(n) => n,
                None => r.len(len, "parameters")?,
            };
            if n != len {
                return Err(bad(format!(
                    "a network of {n} parameters, the config's has {len} (its hidden widths \
                     must be as they were)"
                )));
            }
            networks.push(r.f32s(n)?);
        }
        let n_adams = count(&mut r, "optimisers", parts.optimizers.len())?;
        let mut adams = Vec::with_capacity(n_adams);
        for (_, len) in &parts.optimizers {
            let adam_len = r.len(bytes.len(), "Adam's bytes")?;
            adams.push(Adam::from_bytes(r.take(adam_len)?, *len)?);
        }
        let (updates, owed) = (r.u64()?, r.f64()?);
        let replay = &mut self.replay;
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
        for (net, values) in parts.networks.into_iter().zip(networks) {
            *net = values;
        }
        for ((adam, _), restored) in parts.optimizers.into_iter().zip(adams) {
            *adam = restored;
        }
        *parts.updates = updates;
        self.owed = owed;
        Ok(())
    }
}
