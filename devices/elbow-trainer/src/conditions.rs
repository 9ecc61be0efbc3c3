//! The 15 clinical conditions of the task-trainer paper (Sec. II-B, Fig. 8):
//! healthy, lead-pipe rigidity UPDRS 1-3, cogwheel rigidity UPDRS 1-3, and
//! biceps and triceps spasticity MAS 1, 1+, 2, 3, as behaviour presets.

/// The behaviour families a trainee tells apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// No abnormal tone.
    Healthy,
    /// Lead-pipe rigidity.
    LeadPipe,
    /// Cogwheel rigidity.
    Cogwheel,
    /// Biceps spasticity (resists extension).
    BicepsSpasticity,
    /// Triceps spasticity (resists flexion).
    TricepsSpasticity,
}

/// One condition: the plugin and the choices that make it.
#[derive(Debug, Clone, Copy)]
pub struct Condition {
    /// For people: "LR UPDRS 2".
    pub label: &'static str,
    /// Plugin name.
    pub behaviour: &'static str,
    /// (choice, option) pairs.
    pub choices: &'static [(&'static str, &'static str)],
    /// Family.
    pub family: Family,
    /// Severity within the family ("" for healthy).
    pub severity: &'static str,
}

/// All 15, in the paper's order.
pub const CONDITIONS: [Condition; 15] = [
    Condition {
        label: "Healthy",
        behaviour: "transparency",
        choices: &[],
        family: Family::Healthy,
        severity: "",
    },
    Condition {
        label: "LR UPDRS 1",
        behaviour: "lead-pipe",
        choices: &[("updrs", "1")],
        family: Family::LeadPipe,
        severity: "1",
    },
    Condition {
        label: "LR UPDRS 2",
        behaviour: "lead-pipe",
        choices: &[("updrs", "2")],
        family: Family::LeadPipe,
        severity: "2",
    },
    Condition {
        label: "LR UPDRS 3",
        behaviour: "lead-pipe",
        choices: &[("updrs", "3")],
        family: Family::LeadPipe,
        severity: "3",
    },
    Condition {
        label: "CR UPDRS 1",
        behaviour: "cogwheel",
        choices: &[("updrs", "1")],
        family: Family::Cogwheel,
        severity: "1",
    },
    Condition {
        label: "CR UPDRS 2",
        behaviour: "cogwheel",
        choices: &[("updrs", "2")],
        family: Family::Cogwheel,
        severity: "2",
    },
    Condition {
        label: "CR UPDRS 3",
        behaviour: "cogwheel",
        choices: &[("updrs", "3")],
        family: Family::Cogwheel,
        severity: "3",
    },
    Condition {
        label: "Biceps SP MAS 1",
        behaviour: "spasticity",
        choices: &[("muscle", "biceps"), ("mas", "1")],
        family: Family::BicepsSpasticity,
        severity: "1",
    },
    Condition {
        label: "Biceps SP MAS 1+",
        behaviour: "spasticity",
        choices: &[("muscle", "biceps"), ("mas", "1+")],
        family: Family::BicepsSpasticity,
        severity: "1+",
    },
    Condition {
        label: "Biceps SP MAS 2",
        behaviour: "spasticity",
        choices: &[("muscle", "biceps"), ("mas", "2")],
        family: Family::BicepsSpasticity,
        severity: "2",
    },
    Condition {
        label: "Biceps SP MAS 3",
        behaviour: "spasticity",
        choices: &[("muscle", "biceps"), ("mas", "3")],
        family: Family::BicepsSpasticity,
        severity: "3",
    },
    Condition {
        label: "Triceps SP MAS 1",
        behaviour: "spasticity",
        choices: &[("muscle", "triceps"), ("mas", "1")],
        family: Family::TricepsSpasticity,
        severity: "1",
    },
    Condition {
        label: "Triceps SP MAS 1+",
        behaviour: "spasticity",
        choices: &[("muscle", "triceps"), ("mas", "1+")],
        family: Family::TricepsSpasticity,
        severity: "1+",
    },
    Condition {
        label: "Triceps SP MAS 2",
        behaviour: "spasticity",
        choices: &[("muscle", "triceps"), ("mas", "2")],
        family: Family::TricepsSpasticity,
        severity: "2",
    },
    Condition {
        label: "Triceps SP MAS 3",
        behaviour: "spasticity",
        choices: &[("muscle", "triceps"), ("mas", "3")],
        family: Family::TricepsSpasticity,
        severity: "3",
    },
];
