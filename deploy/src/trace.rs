//! A tick-by-tick trace of episodes as JSON Lines, for analysis outside Rerun.
//!
//! One line per control tick and one per splice, each naming its episode. A tick of a
//! simulated robot gives, in the room frame `G` (m, rad): the true base `[x, y, yaw]`, the
//! grip point (where the fingertips meet), the grip point the arm was commanded to that tick
//! (the command's chest-relative hand target carried through the true chest pose), the
//! gripper's state and command in `[0, 1]`, and every object's position; a splice gives
//! `i*`, the waypoints dropped and the latency split. Hardware ticks carry only the command
//! and the gripper (no true world).

use std::{
    fs::File,
    io::{BufWriter, Write},
    path::{Path, PathBuf},
};

use nalgebra::Point3;
use serde::Serialize;

use crate::{DeployEvent, Error};

/// One tick of the trace.
#[derive(Debug, Serialize)]
struct TickLine<'a> {
    episode: usize,
    t_s: f64,
    /// The gripper as the policy observed it, `[0, 1]`.
    gripper: f64,
    /// The gripper commanded, `[0, 1]`.
    command_gripper: f64,
    /// Whether the base was commanded to stop (no waypoint left).
    stopped: bool,
    /// The true base in `G`: x, y (m), heading (rad).
    base: Option<[f64; 3]>,
    /// The grip point in `G`, m.
    grip_m: Option<[f64; 3]>,
    /// The commanded grip point in `G`, m.
    command_grip_m: Option<[f64; 3]>,
    /// Every object's position in `G`, m, by name.
    objects: Vec<(&'a str, [f64; 3])>,
    /// The sub-goals reached so far, by label.
    reached: Vec<&'a str>,
}

/// One splice of the trace.
#[derive(Debug, Serialize)]
struct SpliceLine {
    episode: usize,
    t_s: f64,
    i_star: usize,
    dropped: usize,
    /// Image input, network and dispatch latency, ms.
    latency_ms: [f64; 3],
}

/// Writes the trace of every episode of a deployment to one JSON Lines file.
pub struct TraceWriter {
    out: BufWriter<File>,
    path: PathBuf,
    episode: usize,
    failed: Option<std::io::Error>,
}

impl TraceWriter {
    /// A new trace at `path` (created or truncated).
    pub fn create(path: &Path) -> Result<Self, Error> {
        let file = File::create(path).map_err(|source| Error::Io {
            source,
            path: path.to_owned(),
        })?;
        Ok(Self {
            out: BufWriter::new(file),
            path: path.to_owned(),
            episode: 0,
            failed: None,
        })
    }

    /// The events that follow belong to episode `episode`.
    pub fn episode(&mut self, episode: usize) {
        self.episode = episode;
    }

    /// Writes one event's line (ticks and splices; the start and images have none). The first
    /// write error is kept and returned by [`Self::finish`]; later lines are skipped.
    pub fn log(&mut self, e: &DeployEvent) {
        if self.failed.is_some() {
            return;
        }
        let line = match e {
            DeployEvent::Tick {
                t_s,
                state,
                command,
                world,
            } => {
                let w = world.as_deref();
                let grip_in_hand = Point3::from(mumi_sim::motion::GRIP_POINT_IN_HAND);
                serde_json::to_string(&TickLine {
                    episode: self.episode,
                    t_s: *t_s,
                    gripper: state.gripper,
                    command_gripper: command.gripper,
                    stopped: command.is_stop(),
                    base: w.map(|w| [w.base.x_m, w.base.y_m, w.base.yaw_rad]),
                    grip_m: w.map(|w| w.grip_m.into()),
                    command_grip_m: w.map(|w| {
                        (w.world_from_chest * command.chest_from_hand * grip_in_hand)
                            .coords
                            .into()
                    }),
                    objects: w
                        .map(|w| {
                            w.objects
                                .iter()
                                .map(|(n, p)| (n.as_str(), p.translation.vector.into()))
                                .collect()
                        })
                        .unwrap_or_default(),
                    reached: w
                        .map(|w| {
                            w.goals
                                .iter()
                                .filter(|g| g.reached())
                                .map(|g| g.label.as_str())
                                .collect()
                        })
                        .unwrap_or_default(),
                })
            }
            DeployEvent::Splice { t_s, splice, .. } => serde_json::to_string(&SpliceLine {
                episode: self.episode,
                t_s: *t_s,
                i_star: splice.i_star,
                dropped: splice.dropped,
                latency_ms: [splice.input_ms, splice.network_ms, splice.dispatch_ms],
            }),
            DeployEvent::Start { .. } | DeployEvent::Images { .. } => return,
        };
        let written = match line {
            Ok(l) => writeln!(self.out, "{l}"),
            Err(err) => Err(std::io::Error::other(err)),
        };
        if let Err(err) = written {
            self.failed = Some(err);
        }
    }

    /// Flushes the trace; the first write error, if any, naming the file.
    pub fn finish(mut self) -> Result<(), Error> {
        let flushed = match self.failed.take() {
            Some(err) => Err(err),
            None => self.out.flush(),
        };
        flushed.map_err(|source| Error::Io {
            source,
            path: self.path,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ReplayPolicy, RobotConfig, SimBackend, run_simulated};
    use mumi_labeling::Action;
    use mumi_sim::{RigConfig, SimRobotConfig, Task};

    #[test]
    fn a_held_robot_traces_every_tick_with_its_command_on_its_grip_point() {
        let cfg = RobotConfig::default();
        let sim = SimRobotConfig {
            time_limit_s: 1.0,
            ..SimRobotConfig::default()
        };
        let rig = RigConfig {
            width: 32,
            height: 20,
            ..RigConfig::default()
        };
        let mut robot = SimBackend::trial(Task::BookPlacement, 3, &rig, &sim, 0.0).unwrap();
        let mut source = ReplayPolicy::new("hold", vec![Action::hold(1.0); 40], cfg.dt_s(), 0.0);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("trace.jsonl");
        let mut trace = TraceWriter::create(&path).unwrap();
        trace.episode(4);
        let summary =
            run_simulated(&mut robot, &mut source, &cfg, 1.0, &mut |e| trace.log(e)).unwrap();
        trace.finish().unwrap();
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&path)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let ticks: Vec<&serde_json::Value> =
            lines.iter().filter(|l| l.get("grip_m").is_some()).collect();
        assert_eq!(
            ticks.len() as f64,
            (summary.duration_s / cfg.dt_s()).round()
        );
        assert_eq!(lines.len() - ticks.len(), summary.splices);
        assert!(lines.iter().all(|l| l["episode"] == 4));
        let xyz =
            |v: &serde_json::Value| -> [f64; 3] { std::array::from_fn(|k| v[k].as_f64().unwrap()) };
        // Held still, the arm sits on its command: the two grip points agree to a centimetre.
        let last = ticks.last().unwrap();
        let (grip, command) = (xyz(&last["grip_m"]), xyz(&last["command_grip_m"]));
        let gap = (0..3)
            .map(|k| (grip[k] - command[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(gap < 0.01, "grip {grip:?}, commanded {command:?}");
        assert_eq!(last["objects"][0][0], "book");
    }

    #[test]
    fn a_trace_that_cannot_be_created_names_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing").join("trace.jsonl");
        let err = TraceWriter::create(&path).err().unwrap();
        assert!(err.to_string().contains("trace.jsonl"), "{err}");
    }
}
