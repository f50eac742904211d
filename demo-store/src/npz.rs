//! `.npz` demonstrations in the layout of the Python ecosystem (OpenAI baselines' GAIL
//! dataset and the POfD reimplementations built on it), `docs/NPZ.md`:
//!
//! - baselines layout: `obs` (N, T, obs_dim), `acs` (N, T, act_dim) or (N, T) for discrete,
//!   optional `rews` (N, T) and `ep_rets` (N,);
//! - flat layout: `obs` (L, obs_dim), `acs` (L, act_dim) or (L,), `ep_lens` (N,) summing to L,
//!   optional `rews` (L,) and `ep_rets` (N,).
//!
//! Both are imported (float32 or float64; discrete actions as integers, whole floats, or
//! one-hot rows); the flat layout is exported, with float32 obs/acs, int64 discrete actions
//! and float64 returns. Every refusal names the key and the numbers.

use std::collections::HashMap;
use std::io::{Cursor, Read, Write};

use pofd_core::EnvSpec;
use pofd_core::demo::Demonstration;
use pofd_core::env::ActionSpec;

use crate::Error;

/// One array of a .npy file, values widened to f64.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub values: Vec<f64>,
    /// Integer or boolean dtype.
    pub integer: bool,
}

fn bad(msg: String) -> Error {
    Error::Npz(msg)
}

/// Parses one .npy (format 1.0, 2.0 or 3.0; C order; numeric dtypes).
pub fn parse_npy(key: &str, bytes: &[u8]) -> Result<Array, Error> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad(format!("{key}: not a .npy array (bad magic)")));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            12,
        ),
        v => return Err(bad(format!("{key}: unsupported .npy format version {v}"))),
    };
    let header = bytes
        .get(start..start + header_len)
        .ok_or_else(|| bad(format!("{key}: truncated .npy header")))?;
    let header =
        std::str::from_utf8(header).map_err(|_| bad(format!("{key}: header is not text")))?;
    let field = |name: &str| -> Result<&str, Error> {
        let at = header
            .find(&format!("'{name}'"))
            .ok_or_else(|| bad(format!("{key}: .npy header has no '{name}'")))?;
        let rest = header[at + name.len() + 2..].trim_start();
        rest.strip_prefix(':')
            .map(str::trim_start)
            .ok_or_else(|| bad(format!("{key}: malformed .npy header")))
    };
    let descr = field("descr")?;
    let descr = descr
        .strip_prefix('\'')
        .and_then(|d| d.split('\'').next())
        .ok_or_else(|| bad(format!("{key}: malformed dtype")))?;
    if field("fortran_order")?.starts_with("True") {
        return Err(bad(format!(
            "{key}: Fortran-ordered arrays are not supported (save with np.ascontiguousarray)"
        )));
    }
    let shape_text = field("shape")?;
    let shape_text = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| bad(format!("{key}: malformed shape")))?;
    let shape = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| bad(format!("{key}: malformed shape ({shape_text})")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| bad(format!("{key}: shape {shape:?} is too large")))?;
    let (order, kind, size) = {
        let mut c = descr.chars();
        let order = c.next().unwrap_or('<');
        let kind = c.next().unwrap_or('?');
        let size: usize = c
            .as_str()
            .parse()
            .map_err(|_| bad(format!("{key}: unsupported dtype {descr}")))?;
        (order, kind, size)
    };
    let data = &bytes[start + header_len..];
    let need = count
        .checked_mul(size)
        .ok_or_else(|| bad(format!("{key}: shape {shape:?} is too large")))?;
    if data.len() < need {
        return Err(bad(format!(
            "{key}: {} data bytes for shape {shape:?} of {descr} (needs {need})",
            data.len()
        )));
    }
    let big = order == '>';
    let word = |i: usize| -> [u8; 8] {
        let mut w = [0u8; 8];
        let src = &data[i * size..(i + 1) * size];
        if big {
            for (j, b) in src.iter().rev().enumerate() {
                w[j] = *b;
            }
        } else {
            w[..size].copy_from_slice(src);
        }
        w
    };
    let values: Vec<f64> = match (kind, size) {
        ('f', 4) => (0..count)
            .map(|i| f32::from_le_bytes(word(i)[..4].try_into().unwrap()) as f64)
            .collect(),
        ('f', 8) => (0..count).map(|i| f64::from_le_bytes(word(i))).collect(),
        ('i', 1 | 2 | 4 | 8) => (0..count)
            .map(|i| {
                let w = word(i);
                let shift = 64 - 8 * size as u32;
                ((i64::from_le_bytes(w) << shift) >> shift) as f64
            })
            .collect(),
        ('u' | 'b', 1 | 2 | 4 | 8) => (0..count)
            .map(|i| u64::from_le_bytes(word(i)) as f64)
            .collect(),
        _ => {
            return Err(bad(format!(
                "{key}: unsupported dtype {descr} (use float32/float64 or integers)"
            )));
        }
    };
    Ok(Array {
        shape,
        values,
        integer: kind != 'f',
    })
}

/// Writes one C-order little-endian .npy (format 1.0).
fn write_npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Pad so that the data starts on a 64-byte boundary, ending with a newline.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn read_arrays(bytes: &[u8]) -> Result<HashMap<String, Array>, Error> {
    let mut zip = zip::ZipArchive::new(Cursor::new(bytes))
        .map_err(|e| bad(format!("not an .npz (zip) file: {e}")))?;
    let mut arrays = HashMap::new();
    for i in 0..zip.len() {
        let mut entry = zip
            .by_index(i)
            .map_err(|e| bad(format!("zip entry {i}: {e}")))?;
        let name = entry
            .name()
            .map_err(|e| bad(format!("zip entry {i}: {e}")))?
            .trim_end_matches(".npy")
            .to_string();
        let limit = 1u64 << 31;
        if entry.size() > limit {
            return Err(bad(format!(
                "{name}: {} bytes is over the {limit}-byte limit",
                entry.size()
            )));
        }
        let mut buf = Vec::with_capacity(entry.size() as usize);
        entry
            .by_ref()
            .take(limit)
            .read_to_end(&mut buf)
            .map_err(|e| bad(format!("{name}: {e}")))?;
        let array = parse_npy(&name, &buf)?;
        arrays.insert(name, array);
    }
    Ok(arrays)
}

/// Imports a .npz for an env; returns the demonstration and notes on how it was read.
pub fn import(
    bytes: &[u8],
    spec: &'static EnvSpec,
    source: &str,
) -> Result<(Demonstration, Vec<String>), Error> {
    let arrays = read_arrays(bytes)?;
    let mut notes = Vec::new();
    let get = |k: &str| {
        arrays.get(k).ok_or_else(|| {
            bad(format!("{k}: missing (keys present: {})", {
                let mut keys: Vec<&str> = arrays.keys().map(String::as_str).collect();
                keys.sort();
                keys.join(", ")
            }))
        })
    };
    let obs = get("obs")?;
    let acs = get("acs")?;
    let d = spec.obs_dim;
    // Layout from obs: (N, T, D) baselines or (L, D) flat.
    let (lengths, steps) = match obs.shape.as_slice() {
        [n, t, od] => {
            if *od != d {
                return Err(bad(format!(
                    "obs: observation size {od}, but {} has {d}",
                    spec.id
                )));
            }
            notes.push(format!("baselines layout: {n} episodes of {t} steps"));
            (vec![*t; *n], n * t)
        }
        [l, od] => {
            if *od != d {
                return Err(bad(format!(
                    "obs: observation size {od}, but {} has {d}",
                    spec.id
                )));
            }
            let lens = get("ep_lens")
                .map_err(|_| bad("ep_lens: required with a flat (L, obs_dim) obs".into()))?;
            if lens.shape.len() != 1 || lens.values.iter().any(|x| x.fract() != 0.0 || *x < 1.0) {
                return Err(bad(format!(
                    "ep_lens: must be positive whole numbers of shape (N,), got shape {:?}",
                    lens.shape
                )));
            }
            let lens: Vec<usize> = lens.values.iter().map(|&x| x as usize).collect();
            let sum: usize = lens.iter().sum();
            if sum != *l {
                return Err(bad(format!(
                    "ep_lens: sums to {sum}, but obs has {l} steps"
                )));
            }
            notes.push(format!("flat layout: {} episodes, {l} steps", lens.len()));
            (lens, *l)
        }
        other => {
            return Err(bad(format!(
                "obs: shape {other:?}, expected (N, T, {d}) or (L, {d})"
            )));
        }
    };
    if steps == 0 {
        return Err(bad("obs: holds no step".into()));
    }
    let lead = obs.shape.len() - 1;
    let acs_lead: &[usize] = &obs.shape[..lead];
    let (actions, action_dim, discrete) = match spec.action {
        ActionSpec::Discrete { n } => {
            if acs.shape.as_slice() == acs_lead {
                let kind = if acs.integer {
                    "integer"
                } else {
                    "whole-number float"
                };
                notes.push(format!("discrete actions as {kind} indices"));
                (acs.values.clone(), 1, true)
            } else if acs.shape.len() == lead + 1
                && &acs.shape[..lead] == acs_lead
                && acs.shape[lead] == n
            {
                let mut idx = Vec::with_capacity(steps);
                for (i, row) in acs.values.chunks_exact(n).enumerate() {
                    let ones = row.iter().filter(|&&x| x == 1.0).count();
                    let zeros = row.iter().filter(|&&x| x == 0.0).count();
                    if ones != 1 || zeros != n - 1 {
                        return Err(bad(format!(
                            "acs: row {i} is neither an index nor one-hot: {row:?}"
                        )));
                    }
                    idx.push(row.iter().position(|&x| x == 1.0).unwrap() as f64);
                }
                notes.push(format!("discrete actions as one-hot rows of {n}"));
                (idx, 1, true)
            } else {
                return Err(bad(format!(
                    "acs: shape {:?}, expected {acs_lead:?} indices or {acs_lead:?} x {n} one-hot for {}",
                    acs.shape, spec.id
                )));
            }
        }
        ActionSpec::Box { dim, .. } => {
            let mut want = acs_lead.to_vec();
            want.push(dim);
            if acs.shape != want {
                return Err(bad(format!(
                    "acs: shape {:?}, expected {want:?} for {}",
                    acs.shape, spec.id
                )));
            }
            (acs.values.clone(), dim, false)
        }
    };
    let rewards = match arrays.get("rews") {
        None => None,
        Some(r) => {
            if r.shape.as_slice() != acs_lead {
                return Err(bad(format!(
                    "rews: shape {:?}, expected {acs_lead:?}",
                    r.shape
                )));
            }
            Some(r.values.iter().map(|&x| x as f32).collect())
        }
    };
    let episode_returns = match arrays.get("ep_rets") {
        None => None,
        Some(r) => {
            if r.shape != [lengths.len()] {
                return Err(bad(format!(
                    "ep_rets: shape {:?}, expected ({},)",
                    r.shape,
                    lengths.len()
                )));
            }
            Some(r.values.clone())
        }
    };
    let demo = Demonstration {
        env_id: spec.id.to_string(),
        source: source.to_string(),
        obs_dim: d,
        action_dim,
        discrete,
        obs: obs.values.iter().map(|&x| x as f32).collect(),
        actions: actions.iter().map(|&x| x as f32).collect(),
        rewards,
        episode_lengths: lengths,
        episode_returns,
        sparse_returns: None,
    };
    // Non-finite values, out-of-range indices, and float64 values that overflow float32.
    demo.validate().map_err(|e| {
        let msg = e.to_string().replace("bad demonstration: ", "");
        bad(msg
            .replace("actions:", "acs:")
            .replace("rewards:", "rews:")
            .replace("episode_returns:", "ep_rets:"))
    })?;
    Ok((demo, notes))
}

/// Exports the flat layout.
pub fn export(demo: &Demonstration) -> Result<Vec<u8>, Error> {
    let mut zip = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let opts =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    let l = demo.len();
    let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let mut entries: Vec<(&str, Vec<u8>)> = vec![(
        "obs",
        write_npy("<f4", &[l, demo.obs_dim], &f32s(&demo.obs)),
    )];
    entries.push(if demo.discrete {
        let data: Vec<u8> = demo
            .actions
            .iter()
            .flat_map(|&a| (a as i64).to_le_bytes())
            .collect();
        ("acs", write_npy("<i8", &[l], &data))
    } else {
        (
            "acs",
            write_npy("<f4", &[l, demo.action_dim], &f32s(&demo.actions)),
        )
    });
    let lens: Vec<u8> = demo
        .episode_lengths
        .iter()
        .flat_map(|&n| (n as i64).to_le_bytes())
        .collect();
    entries.push((
        "ep_lens",
        write_npy("<i8", &[demo.episode_lengths.len()], &lens),
    ));
    if let Some(r) = &demo.rewards {
        entries.push(("rews", write_npy("<f4", &[l], &f32s(r))));
    }
    let returns = demo.episode_returns.clone().or_else(|| {
        let r = demo.rewards.as_ref()?;
        let mut at = 0;
        Some(
            demo.episode_lengths
                .iter()
                .map(|&n| {
                    let s = r[at..at + n].iter().map(|&x| f64::from(x)).sum();
                    at += n;
                    s
                })
                .collect(),
        )
    });
    if let Some(rets) = returns {
        let data: Vec<u8> = rets.iter().flat_map(|x| x.to_le_bytes()).collect();
        entries.push(("ep_rets", write_npy("<f8", &[rets.len()], &data)));
    }
    for (name, data) in entries {
        zip.start_file(format!("{name}.npy"), opts)
            .map_err(|e| bad(e.to_string()))?;
        zip.write_all(&data).map_err(|e| bad(e.to_string()))?;
    }
    Ok(zip.finish().map_err(|e| bad(e.to_string()))?.into_inner())
}
