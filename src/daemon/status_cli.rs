//! `chameleon status`: reads the running head's status socket.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::daemon::status::{Event, StatusSnapshot};

/// Where the service's socket is (systemd's `RuntimeDirectory=chameleon`).
pub(crate) const DEFAULT_SOCKET: &str = "/run/chameleon/status.sock";

#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    /// The status socket of the running head.
    #[arg(long, value_name = "PATH", default_value = DEFAULT_SOCKET)]
    pub(crate) socket: PathBuf,
    /// JSON lines (one snapshot, or one per update with --watch) for scripts.
    #[arg(long)]
    pub(crate) json: bool,
    /// Follow: a new snapshot each time the status changes, until Ctrl-C.
    #[arg(long, conflicts_with = "events")]
    pub(crate) watch: bool,
    /// Follow the event stream (saccades, target found and lost, PTU errors
    /// and reconnects, configuration reloads) instead of the status.
    #[arg(long)]
    pub(crate) events: bool,
}

#[derive(Debug, thiserror::Error)]
pub(crate) enum StatusClientError {
    #[error(
        "cannot connect to the status socket {path}: {source} (is the head running, and are you in its group?)"
    )]
    Connect {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the status socket {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the status socket {path} sent a line that is not a {what}: {line:?}")]
    BadLine {
        path: PathBuf,
        what: &'static str,
        line: String,
    },
    #[error("the status socket {path} closed without answering")]
    NoAnswer { path: PathBuf },
}

pub fn run(args: &StatusArgs) -> anyhow::Result<ExitCode> {
    let request = if args.events {
        "events"
    } else if args.watch {
        "watch"
    } else {
        "status"
    };
    let path = args.socket.clone();
    let io = |source| StatusClientError::Io {
        path: path.clone(),
        source,
    };
    let mut stream = UnixStream::connect(&path).map_err(|source| StatusClientError::Connect {
        path: path.clone(),
        source,
    })?;
    if request == "status" {
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .map_err(io)?;
    }
    stream
        .write_all(format!("{request}\n").as_bytes())
        .map_err(io)?;
    let mut answered = false;
    let stdout = std::io::stdout();
    for line in BufReader::new(stream).lines() {
        let line = line.map_err(io)?;
        answered = true;
        let text = if args.events {
            match serde_json::from_str::<Event>(&line) {
                Ok(event) if !args.json => event_line(&event),
                // Unknown kinds (a newer head, a "missed" notice) pass as they are.
                _ => line,
            }
        } else {
            let snapshot: StatusSnapshot =
                serde_json::from_str(&line).map_err(|_| StatusClientError::BadLine {
                    path: path.clone(),
                    what: "status snapshot",
                    line: line.clone(),
                })?;
            if args.json { line } else { human(&snapshot) }
        };
        let mut out = stdout.lock();
        // A closed pipe (`| head`) ends the command quietly.
        if writeln!(out, "{text}").and_then(|_| out.flush()).is_err() {
            break;
        }
    }
    if !answered {
        return Err(StatusClientError::NoAnswer { path }.into());
    }
    Ok(ExitCode::SUCCESS)
}

fn event_line(event: &Event) -> String {
    let mut detail = serde_json::to_value(&event.kind).unwrap_or_default();
    let name = detail
        .get("event")
        .and_then(|v| v.as_str())
        .unwrap_or("event")
        .to_string();
    if let Some(map) = detail.as_object_mut() {
        map.remove("event");
    }
    let detail = match &detail {
        serde_json::Value::Object(map) if map.is_empty() => String::new(),
        other => format!(" {other}"),
    };
    format!(
        "{:10.3} s  {:<8} {name}{detail}",
        event.t_s,
        event.side.as_deref().unwrap_or("head")
    )
}

/// The snapshot for a person.
pub(crate) fn human(s: &StatusSnapshot) -> String {
    let mut out = format!(
        "chameleon {} at t = {:.1} s; configuration {} ({} reloads)\n",
        s.state, s.t_s, s.config, s.config_reloads
    );
    let opt = |v: Option<f64>, unit: &str| v.map_or("-".to_string(), |v| format!("{v:.1} {unit}"));
    for side in &s.sides {
        out.push_str(&format!(
            "side {}: {}{}",
            side.name,
            side.mode.as_deref().unwrap_or("no cycle yet"),
            side.region
                .map_or(String::new(), |r| format!(", region {r}")),
        ));
        match side.target_px {
            Some([x, y]) => out.push_str(&format!(", target seen at ({x:.1}, {y:.1}) px")),
            None => out.push_str(", target not in view"),
        }
        if let Some(t) = &side.target_estimate {
            out.push_str(&format!(
                ", estimate az {:.2} deg el {:.2} deg",
                t.azimuth_deg, t.elevation_deg
            ));
        }
        out.push('\n');
        out.push_str(&format!(
            "  head: pan {:.2} deg ({} pos), tilt {:.2} deg ({} pos), read at {:.2} s{}\n",
            side.head.pan_deg,
            side.head.pan_pos,
            side.head.tilt_deg,
            side.head.tilt_pos,
            side.head.read_at_s,
            if side.head.available {
                ""
            } else {
                " (PTU unavailable)"
            }
        ));
        out.push_str(&format!(
            "  {:.1} frames/s ({} frames), {} cycles, {:.1} commands/s of a budget of {:.1}\n",
            side.frame_rate_hz,
            side.frames,
            side.control_cycles,
            side.command_rate_per_s,
            side.command_budget_per_s
        ));
        out.push_str(&format!(
            "  PTU {}: {}, {} protocol (link measured {:.1} commands/s), {} applied, {} refused, {} link losses, limit events pan {} tilt {}, supply {}, temperature {}\n",
            side.ptu.link,
            if side.ptu.available { "up" } else { "DOWN" },
            side.ptu.protocol,
            side.ptu.measured_commands_per_s,
            side.ptu.commands_applied,
            side.ptu.commands_refused,
            side.ptu.link_losses,
            side.ptu.limit_events[0],
            side.ptu.limit_events[1],
            opt(side.ptu.supply_v, "V"),
            opt(side.ptu.temperature_f, "degF"),
        ));
    }
    let requests: Vec<String> = s
        .planner
        .last_requests
        .iter()
        .map(|r| match r.horizon {
            Some(n) => format!(
                "{} to region {} (step {}, horizon {n})",
                r.side, r.region, r.step
            ),
            None => format!("{} to region {} (step {})", r.side, r.region, r.step),
        })
        .collect();
    out.push_str(&format!(
        "planner: {}; belief: {}",
        if requests.is_empty() {
            "no request yet".to_string()
        } else {
            requests.join(", ")
        },
        s.planner
            .belief
            .as_ref()
            .map_or("not published".to_string(), |b| format!(
                "most likely region {} ({:.2}), absent {:.2}, in view {:.2}, entropy {:.2} bits",
                b.most_likely_region,
                b.most_likely_probability,
                b.absent,
                b.in_view,
                b.entropy_bits
            ))
    ));
    out.push('\n');
    out.push_str(&range_line(s));
    out
}

/// The range line of the human status.
fn range_line(s: &StatusSnapshot) -> String {
    match &s.range {
        None => "range: none (no two sides have held the target at once)".to_string(),
        Some(r) => format!(
            "range: {:.3} m +- {:.3} m (95 %), {} and {}, vergence {:.2} deg, target at ({:.3}, {:.3}, {:.3}) m, {:.2} s ago",
            r.range_m,
            r.range_uncertainty_m,
            r.sides[0],
            r.sides[1],
            r.vergence_deg,
            r.point_m[0],
            r.point_m[1],
            r.point_m[2],
            (s.t_s - r.t_s).max(0.0),
        ),
    }
}
