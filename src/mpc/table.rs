//! Table files: an explicit law with the full problem it solves, versioned and checked.
//!
//! Layout (UTF-8, two lines):
//!
//! ```text
//! {"format":"chameleon-mpc-table","version":2,...,"checksum":"<fnv1a-64 of line 2>"}\n
//! {"parameters":[...],"terminal_set":...,"law":{...}}\n
//! ```
//!
//! Line 1 is the [`Header`]: format name and version, generator version, the problem as
//! data, a fingerprint of the problem, region and law counts, and the length and FNV-1a 64
//! checksum of line 2, the [`Body`]. The checksum covers the body's bytes as written, so it
//! does not depend on float parsing. Generation is deterministic (no clocks, no hash-order
//! iteration, single-threaded clarabel): the same problem gives a byte-identical file.
//!
//! Loading refuses anything that does not check out (truncation, corruption, another
//! version, a problem other than the expected one) with a [`TableError`] that names the
//! file, says why, and gives the command that regenerates it. It never panics: the law is
//! validated index by index before it is handed out.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::locate::ExplicitLaw;
use super::problem::{Method, MpcProblem, RawProblem};

pub(crate) const FORMAT: &str = "chameleon-mpc-table";
/// 2: the search tree with primary and fallback leaf lists, leaf rows by index (locate.rs).
pub const VERSION: u32 = 2;

/// Line 1 of a table file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    pub(crate) format: String,
    pub(crate) version: u32,
    /// `chameleon` version that wrote the file.
    pub(crate) generator: String,
    pub(crate) problem: RawProblem,
    /// FNV-1a 64 of the problem's canonical JSON, hex.
    pub(crate) fingerprint: String,
    pub regions: usize,
    pub laws: usize,
    pub(crate) body_bytes: usize,
    /// FNV-1a 64 of line 2, hex.
    pub(crate) checksum: String,
}

/// A polytope `A x <= b` in a file (rows of `A`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct HalfSpaces {
    pub(crate) A: Vec<Vec<f64>>,
    pub(crate) b: Vec<f64>,
}

/// Line 2 of a table file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Body {
    /// Parameter order and meaning (`x0[i]`: entry i of the initial state; `w[i]`: entry i of
    /// the known constant disturbance).
    pub parameters: Vec<String>,
    /// The terminal set actually used (for `terminal = "lqr"`, the computed set).
    pub(crate) terminal_set: Option<HalfSpaces>,
    /// The terminal penalty actually used.
    pub(crate) P: Vec<Vec<f64>>,
    /// Output: the first input `u_0`.
    pub(crate) law: ExplicitLaw,
}

/// A loaded or generated table.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub header: Header,
    pub body: Body,
}

/// Why a table could not be generated, written or loaded.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum TableError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {reason}; regenerate it with `{regenerate}`")]
    Invalid {
        path: PathBuf,
        reason: String,
        regenerate: String,
    },
    #[error(transparent)]
    Mpc(#[from] super::error::MpcError),
}

/// FNV-1a 64: tiny, dependency-free, and enough to catch corruption (not an attacker).
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The fingerprint of a problem: FNV-1a 64 of its canonical JSON.
pub(crate) fn fingerprint(problem: &RawProblem) -> String {
    // Serialising plain data to a string cannot fail.
    let json = serde_json::to_string(problem).unwrap_or_default();
    format!("{:016x}", fnv1a64(json.as_bytes()))
}

/// What generation did.
#[derive(Debug, Clone)]
pub struct Generated {
    pub table: Table,
    pub seconds: f64,
}

fn rows(M: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..M.nrows())
        .map(|i| M.row(i).iter().copied().collect())
        .collect()
}

impl Table {
    /// Solves the problem explicitly and builds the table.
    pub fn generate(raw: &RawProblem) -> Result<Generated, TableError> {
        let t0 = Instant::now();
        let problem = MpcProblem::from_raw(raw)?;
        let regions = match problem.method {
            // The min-max problem (6.2) and the saccades (6.3): dynamic programming, one
            // small mpLP per stage.
            Method::Dp => super::minmax::solve_dp(&problem, problem.disturbance.as_ref())?.0,
            Method::Batch => problem.condense()?.mpqp(problem.rho)?.solve()?.regions,
        };
        let law = ExplicitLaw::new(&regions, problem.n_u())?;
        let body = Body {
            parameters: (0..problem.n_x())
                .map(|i| format!("x0[{i}]"))
                .chain((0..problem.n_w()).map(|i| format!("w[{i}]")))
                .collect(),
            terminal_set: problem.X_f.as_ref().map(|t| HalfSpaces {
                A: rows(t.A()),
                b: t.b().iter().copied().collect(),
            }),
            P: rows(&problem.P),
            law,
        };
        let body_json = serde_json::to_string(&body).map_err(|e| TableError::Invalid {
            path: PathBuf::new(),
            reason: format!("cannot serialise: {e}"),
            regenerate: String::new(),
        })?;
        let header = Header {
            format: FORMAT.into(),
            version: VERSION,
            generator: env!("CARGO_PKG_VERSION").into(),
            problem: raw.clone(),
            fingerprint: fingerprint(raw),
            regions: body.law.n_regions(),
            laws: body.law.n_laws(),
            body_bytes: body_json.len(),
            checksum: format!("{:016x}", fnv1a64(body_json.as_bytes())),
        };
        Ok(Generated {
            table: Table { header, body },
            seconds: t0.elapsed().as_secs_f64(),
        })
    }

    /// The file's bytes (deterministic).
    pub fn to_bytes(&self) -> Vec<u8> {
        let h = serde_json::to_string(&self.header).unwrap_or_default();
        let b = serde_json::to_string(&self.body).unwrap_or_default();
        format!("{h}\n{b}\n").into_bytes()
    }

    /// Writes the file (to a temporary name first, so a reader never sees half a table).
    pub fn write(&self, path: &Path) -> Result<(), TableError> {
        let io = |source| TableError::Io {
            path: path.to_path_buf(),
            source,
        };
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, self.to_bytes()).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads and checks a table; `expected` is the problem the caller runs with (its
    /// fingerprint must match).
    pub fn load(path: &Path, expected: Option<&RawProblem>) -> Result<Table, TableError> {
        let bytes = std::fs::read(path).map_err(|source| TableError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path, expected)
    }

    /// [`Self::load`] on bytes; `path` only names the source in errors.
    pub fn from_bytes(
        bytes: &[u8],
        path: &Path,
        expected: Option<&RawProblem>,
    ) -> Result<Table, TableError> {
        let regenerate = |name: &str| {
            format!("chameleon tables generate --problem <problem file of {name}> --out <dir>")
        };
        let bad = |reason: String, name: &str| TableError::Invalid {
            path: path.to_path_buf(),
            reason,
            regenerate: regenerate(name),
        };
        let text = std::str::from_utf8(bytes).map_err(|_| bad("not UTF-8".into(), "it"))?;
        let Some((line1, rest)) = text.split_once('\n') else {
            return Err(bad("truncated (no header line)".into(), "it"));
        };
        let header: Header = serde_json::from_str(line1)
            .map_err(|e| bad(format!("unreadable header: {e}"), "it"))?;
        let name = header.problem.name.clone();
        if header.format != FORMAT {
            return Err(bad(
                format!("not a table file (format {:?})", header.format),
                &name,
            ));
        }
        if header.version != VERSION {
            return Err(bad(
                format!(
                    "format version {} (this program reads {VERSION})",
                    header.version
                ),
                &name,
            ));
        }
        let body_text = rest.strip_suffix('\n').unwrap_or(rest);
        if body_text.len() != header.body_bytes {
            return Err(bad(
                format!(
                    "truncated or padded: body has {} bytes, header says {}",
                    body_text.len(),
                    header.body_bytes
                ),
                &name,
            ));
        }
        let sum = format!("{:016x}", fnv1a64(body_text.as_bytes()));
        if sum != header.checksum {
            return Err(bad(
                format!(
                    "checksum {sum} does not match the header's {}",
                    header.checksum
                ),
                &name,
            ));
        }
        if fingerprint(&header.problem) != header.fingerprint {
            return Err(bad(
                "the problem in the header does not match its fingerprint".into(),
                &name,
            ));
        }
        if let Some(p) = expected {
            let want = fingerprint(p);
            if want != header.fingerprint {
                return Err(bad(
                    format!(
                        "made for problem fingerprint {} but the configuration has {want}",
                        header.fingerprint
                    ),
                    &name,
                ));
            }
        }
        let body: Body = serde_json::from_str(body_text)
            .map_err(|e| bad(format!("unreadable body: {e}"), &name))?;
        body.law
            .validate()
            .map_err(|e| bad(format!("inconsistent law: {e}"), &name))?;
        let n = header.problem.A.len()
            + header
                .problem
                .E
                .as_ref()
                .and_then(|E| E.first())
                .map_or(0, Vec::len);
        if body.law.n_theta() != n || body.parameters.len() != n {
            return Err(bad(
                "law dimension differs from the problem's parameters".into(),
                &name,
            ));
        }
        if body.law.n_regions() != header.regions || body.law.n_laws() != header.laws {
            return Err(bad(
                "region or law count differs from the header".into(),
                &name,
            ));
        }
        Ok(Table { header, body })
    }

    pub fn law(&self) -> &ExplicitLaw {
        &self.body.law
    }
}
