//! `faulty`: a constant torque (and a damper, of either sign) that
//! misbehaves on purpose after `after_steps` steps, for the fault-injection
//! and passivity tests. Not a pathology.

use tonus_plugin::{
    Activity, Behaviour, Choice, ChoiceOption, Descriptor, Input, Output, Param, ParamValues,
    Setting, export_behaviour,
};

const MODES: &[ChoiceOption] = &[
    ChoiceOption::new(c"none", &[Setting::new(c"mode_code", 0.0)]),
    ChoiceOption::new(c"panic", &[Setting::new(c"mode_code", 1.0)]),
    ChoiceOption::new(c"nan", &[Setting::new(c"mode_code", 2.0)]),
    ChoiceOption::new(c"slow", &[Setting::new(c"mode_code", 3.0)]),
    ChoiceOption::new(c"hang", &[Setting::new(c"mode_code", 4.0)]),
    ChoiceOption::new(c"segfault", &[Setting::new(c"mode_code", 5.0)]),
    ChoiceOption::new(c"huge", &[Setting::new(c"mode_code", 6.0)]),
    ChoiceOption::new(c"spin", &[Setting::new(c"mode_code", 7.0)]),
    ChoiceOption::new(c"allocate", &[Setting::new(c"mode_code", 8.0)]),
];

/// Constant torque, then a fault.
pub struct Faulty {
    torque: f64,
    mode: u32,
    after: u64,
    slow_ms: f64,
    damping: f64,
    steps: u64,
}

impl Behaviour for Faulty {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"faulty",
        version: c"1.0.0",
        description:
            c"Fault injection for tests: constant torque, then panic/NaN/slow/hang/segfault/huge/spin/allocate",
        params: &[
            Param::new(
                c"torque_nm",
                c"N·m",
                -30.0,
                30.0,
                0.5,
                c"Torque before the fault",
            ),
            Param::new(
                c"after_steps",
                c"1",
                0.0,
                1e9,
                0.0,
                c"Steps before the fault",
            ),
            Param::new(c"mode_code", c"1", 0.0, 8.0, 0.0, c"Set by `mode`"),
            Param::new(
                c"slow_ms",
                c"ms",
                0.0,
                1000.0,
                5.0,
                c"How long a slow step takes",
            ),
            Param::new(
                c"damping_nms_per_rad",
                c"N·m·s/rad",
                -10.0,
                10.0,
                0.0,
                c"A damper on top, -b θ': negative pushes the limb along (a sign error)",
            ),
        ],
        choices: &[Choice::new(c"mode", c"How to misbehave", MODES, 0)],
        activity: Activity::Passive,
    };

    fn create(p: &ParamValues) -> Result<Self, String> {
        Ok(Self {
            torque: p.get("torque_nm")?,
            mode: p.get("mode_code")? as u32,
            after: p.get("after_steps")? as u64,
            slow_ms: p.get("slow_ms")?,
            damping: p.get("damping_nms_per_rad")?,
            steps: 0,
        })
    }

    fn step(&mut self, input: &Input, output: &mut Output) {
        self.steps += 1;
        for i in 0..input.joint_count() {
            output.torque[i] = self.torque - self.damping * input.joint[i].velocity;
        }
        if self.steps <= self.after {
            return;
        }
        match self.mode {
            1 => panic!("faulty plugin: panic on purpose"),
            2 => output.torque[0] = f64::NAN,
            3 => std::thread::sleep(std::time::Duration::from_secs_f64(self.slow_ms * 1e-3)),
            4 => loop {
                std::thread::sleep(std::time::Duration::from_secs(1));
            },
            5 => {
                // SAFETY: not safe at all: this is the segfault the test wants.
                unsafe { libc::raise(libc::SIGSEGV) };
            }
            6 => output.torque[0] = 1e6,
            // Never returns, and never gives the CPU back: at real-time
            // priority only a thread above it can see it.
            7 => loop {
                std::hint::spin_loop();
            },
            // A step that asks for memory every time (and renders as usual).
            8 => {
                let block = std::hint::black_box(Box::new([self.steps; 4]));
                output.torque[0] += block[0] as f64 * 0.0;
            }
            _ => {}
        }
    }

    fn reset(&mut self) {
        self.steps = 0;
    }
}

export_behaviour!(Faulty);
