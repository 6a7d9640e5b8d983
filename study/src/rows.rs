//! The rows of the paper's Table I (§V-B), defined once: which network (policy class ×
//! action label) a row deploys and how its chunks are executed, with the paper's figures.

use mumi_deploy::Matching;
use mumi_labeling::Variant;
use mumi_sim::Task;
use serde::{Deserialize, Serialize};

/// The policy class of a network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyClass {
    /// The cross-view diffusion policy: ResNet-18 encoders, FiLM, a 1-D U-Net, DDIM.
    Diffusion,
    /// The ACT baseline: the same encoder, a transformer decoding the chunk in one pass.
    Act,
}

/// A network a study trains: one per task, policy class and action label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Network {
    /// The policy class.
    pub class: PolicyClass,
    /// The action label's hand frame.
    pub variant: Variant,
}

impl Network {
    /// Its name, the run folder's: `dp-chest`, `dp-global`, `act-chest`, `act-global`.
    pub fn name(self) -> &'static str {
        match (self.class, self.variant) {
            (PolicyClass::Diffusion, Variant::Chest) => "dp-chest",
            (PolicyClass::Diffusion, Variant::Global) => "dp-global",
            (PolicyClass::Act, Variant::Chest) => "act-chest",
            (PolicyClass::Act, Variant::Global) => "act-global",
        }
    }
}

/// One row of Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Row {
    /// ACT on global labels, time-indexed chunks.
    ActGlobal,
    /// ACT on chest-relative labels, time-indexed chunks.
    ActChest,
    /// The diffusion policy on global labels, time-indexed chunks.
    DpGlobal,
    /// The diffusion policy on chest-relative labels, time-indexed chunks.
    DpChest,
    /// Mobile UMI: the diffusion policy on chest-relative labels with state matching.
    MobileUmi,
    /// Ablation: global labels with state matching.
    NoDecoupling,
    /// Ablation: chest-relative labels, chunks executed from their first action.
    NoLatencyCompensation,
}

/// A row's figures in the paper's Table I.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperRow {
    /// Success per task, %, in [`Task::ALL`]'s order (tea bag, light, book, household).
    pub success_pct: [f64; 4],
    /// The average over the four tasks, %.
    pub average_pct: f64,
    /// Average time of successful trials, s (`None`: the paper gives N/A).
    pub average_time_s: Option<f64>,
}

impl PaperRow {
    /// The paper's success on `task`, %.
    pub fn on(&self, task: Task) -> f64 {
        let i = Task::ALL.iter().position(|&t| t == task).unwrap_or(0);
        self.success_pct[i]
    }
}

impl Row {
    /// All seven, in the paper's order.
    pub const ALL: [Row; 7] = [
        Row::ActGlobal,
        Row::ActChest,
        Row::DpGlobal,
        Row::DpChest,
        Row::MobileUmi,
        Row::NoDecoupling,
        Row::NoLatencyCompensation,
    ];

    /// Its command-line and file name.
    pub fn name(self) -> &'static str {
        match self {
            Row::ActGlobal => "act-global",
            Row::ActChest => "act-chest",
            Row::DpGlobal => "dp-global",
            Row::DpChest => "dp-chest",
            Row::MobileUmi => "mobile-umi",
            Row::NoDecoupling => "no-decoupling",
            Row::NoLatencyCompensation => "no-latency-compensation",
        }
    }

    /// Its name in the paper's table.
    pub fn title(self) -> &'static str {
        match self {
            Row::ActGlobal => "ACT (global label)",
            Row::ActChest => "ACT (chest-relative label)",
            Row::DpGlobal => "Diffusion Policy (global label)",
            Row::DpChest => "Diffusion Policy (chest-relative label)",
            Row::MobileUmi => "Mobile UMI (Ours)",
            Row::NoDecoupling => "w/o Decoupled Representation",
            Row::NoLatencyCompensation => "w/o Latency Compensation",
        }
    }

    /// The network it deploys.
    pub fn network(self) -> Network {
        let (class, variant) = match self {
            Row::ActGlobal => (PolicyClass::Act, Variant::Global),
            Row::ActChest => (PolicyClass::Act, Variant::Chest),
            Row::DpGlobal | Row::NoDecoupling => (PolicyClass::Diffusion, Variant::Global),
            Row::DpChest | Row::MobileUmi | Row::NoLatencyCompensation => {
                (PolicyClass::Diffusion, Variant::Chest)
            }
        };
        Network { class, variant }
    }

    /// How a new chunk is spliced in.
    pub fn matching(self) -> Matching {
        match self {
            Row::ActGlobal | Row::ActChest | Row::DpGlobal | Row::DpChest => Matching::Time,
            Row::MobileUmi | Row::NoDecoupling => Matching::State,
            Row::NoLatencyCompensation => Matching::None,
        }
    }

    /// What the row is, where the paper leaves a choice open decided (the same words are in
    /// ARCHITECTURE.md).
    pub fn definition(self) -> &'static str {
        match self {
            Row::ActGlobal | Row::ActChest => {
                "ACT (CVAE, z = 0 at inference) predicting the same 11-D increments as the \
                 diffusion policy, from the same images, encoder and schedule; executed as the \
                 original stacks do: receding horizon with time-indexed chunks (the waypoints \
                 the observation's age covers are dropped, round(Δ/dt)), no state matching, no \
                 temporal ensembling (it needs an inference every tick)"
            }
            Row::DpGlobal | Row::DpChest => {
                "the cross-view diffusion policy (the Mobile UMI network itself), executed as \
                 Diffusion Policy and UMI do: time-indexed chunks, no state matching"
            }
            Row::MobileUmi => {
                "the cross-view diffusion policy on chest-relative labels, chunks spliced by \
                 state matching (eq. 6)"
            }
            Row::NoDecoupling => {
                "Mobile UMI with global labels: the hand in the level frame of the first \
                 frame (the episode start at deploy), state matching kept"
            }
            Row::NoLatencyCompensation => {
                "Mobile UMI without latency compensation: each chunk executed from its first \
                 action however stale it is when it lands (no matching, no time index)"
            }
        }
    }

    /// The paper's figures for the row.
    pub fn paper(self) -> PaperRow {
        let (success_pct, average_pct, average_time_s) = match self {
            Row::ActGlobal => ([55.0, 45.0, 38.0, 32.0], 42.5, Some(84.2)),
            Row::ActChest => ([68.0, 58.0, 45.0, 35.0], 51.5, Some(78.5)),
            Row::DpGlobal => ([65.0, 56.0, 50.0, 39.0], 52.5, Some(78.6)),
            Row::DpChest => ([80.0, 72.0, 63.0, 52.0], 66.8, Some(68.3)),
            Row::MobileUmi => ([95.0, 90.0, 80.0, 70.0], 83.8, Some(59.7)),
            Row::NoDecoupling => ([30.0, 20.0, 15.0, 10.0], 18.8, None),
            Row::NoLatencyCompensation => ([75.0, 65.0, 55.0, 45.0], 60.0, Some(72.3)),
        };
        PaperRow {
            success_pct,
            average_pct,
            average_time_s,
        }
    }

    /// The row of a name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == name)
    }
}

impl std::fmt::Display for Row {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_share_four_networks_and_differ_in_one_thing_each() {
        let nets: std::collections::BTreeSet<Network> =
            Row::ALL.iter().map(|r| r.network()).collect();
        assert_eq!(nets.len(), 4);
        // Mobile UMI and DP chest-relative differ only in matching; each ablation in one
        // thing from Mobile UMI.
        let umi = Row::MobileUmi;
        assert_eq!(Row::DpChest.network(), umi.network());
        assert_ne!(Row::DpChest.matching(), umi.matching());
        assert_eq!(Row::NoDecoupling.matching(), umi.matching());
        assert_ne!(Row::NoDecoupling.network().variant, umi.network().variant);
        assert_eq!(Row::NoLatencyCompensation.network(), umi.network());
        assert_eq!(Row::NoLatencyCompensation.matching(), Matching::None);
        for r in Row::ALL {
            assert_eq!(Row::from_name(r.name()), Some(r));
            let p = r.paper();
            let mean = p.success_pct.iter().sum::<f64>() / 4.0;
            // The paper's averages are its four tasks' (rounded to a tenth).
            assert!((mean - p.average_pct).abs() < 0.06, "{r}: {mean}");
        }
        assert_eq!(Row::MobileUmi.paper().on(Task::BookPlacement), 80.0);
    }
}
