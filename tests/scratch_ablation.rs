use std::path::Path;
use tonus_config::Source;
use tonus_elbow_trainer::controller::{ElbowController, Measured, Settings};
use tonus_elbow_trainer::examiner::Operator;
use tonus_elbow_trainer::plant::{Plant, Sensors};
use tonus_elbow_trainer::profile::ElbowProfile;
use tonus_plugin::{Input, Output, Value};

fn run(
    p: &ElbowProfile,
    s: Settings,
    behaviour: &str,
    choices: &[(&str, &str)],
    dir: i32,
) -> (f64, f64) {
    let lib = tonus_plugin_host::Library::open(
        &tonus_plugin_host::find(
            behaviour,
            &[Path::new(env!("CARGO_MANIFEST_DIR")).join("target/release")],
        )
        .unwrap(),
    )
    .unwrap();
    let entries: Vec<(String, Value)> = choices
        .iter()
        .map(|(k, v)| {
            (
                k.to_string(),
                match v.parse::<f64>() {
                    Ok(x) if *k == "onset_s" => Value::Number(x),
                    _ => Value::Text(v.to_string()),
                },
            )
        })
        .collect();
    let vals = lib.info().resolve(&entries).unwrap();
    let mut inst = lib.instantiate(&vals).unwrap();
    let session = Source::from_text("s.toml", "[op]\nkind = \"examiner\"\nrepetitions = 1\n");
    let op = Operator::load(&session, &["op".into()], (45.0, 150.0)).unwrap();
    let params = p.plant_params();
    let dt = 1e-3;
    let mut plant = Plant::new(params, op);
    let mut sensors = Sensors::new(params, 30.0, 150.0, 0.707, dt);
    let mut c = ElbowController::new(p, s, dt);
    let (mut se, mut n, mut peak) = (0.0, 0.0, 0.0f64);
    for k in 0..4000 {
        let r = sensors.read(plant.mechanics());
        let mut input = Input {
            joints: 1,
            dt_s: dt,
            time_s: k as f64 * dt,
            ..Input::default()
        };
        input.joint[0].position = r.forearm_angle;
        input.joint[0].velocity = r.forearm_velocity;
        input.joint[0].acceleration = r.forearm_acceleration;
        let mut out = Output::default();
        inst.step(&input, &mut out);
        let tb = out.torque[0].clamp(-25.0, 25.0);
        let (cmd, d, e) = c.step(&Measured::from_reading(&r), tb);
        peak = peak.max(tb.abs());
        let th = r.forearm_angle.to_degrees();
        let v = r.forearm_velocity;
        let moving =
            th > 47.1 && th < 147.9 && v.abs() > 0.126 && (dir == 0 || (dir > 0) == (v > 0.0));
        if moving {
            se += (d - e) * (d - e);
            n += 1.0;
        }
        if std::env::var("TRACE").is_ok() && k % 20 == 0 {
            eprintln!("{k} th={th:.1} v={v:.2} tb={tb:.2} d={d:.2} e={e:.2} cmd={cmd:.2}");
        }
        plant.step(cmd, dt);
    }
    ((se / n).sqrt(), peak)
}

#[test]
fn scratch() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/elbow-trainer.toml");
    let mut p = ElbowProfile::load(&Source::read(path).unwrap()).unwrap();
    if let Ok(g) = std::env::var("GAINS") {
        let g: Vec<f64> = g.split(',').map(|x| x.parse().unwrap()).collect();
        use tonus_config::{NonNegative, Positive};
        p.controller.velocity_kp_nms_per_rad = Positive::literal(g[0]);
        p.controller.velocity_ki_nm_per_rad = NonNegative::literal(g[1]);
        p.controller.torque_kp_rad_per_nms = Positive::literal(g[2]);
        p.controller.torque_ki_rad_per_nms2 = NonNegative::literal(g[3]);
        p.controller.torque_kp_high_gain_rad_per_nms = Positive::literal(g[4]);
        p.controller.torque_ki_high_gain_rad_per_nms2 = NonNegative::literal(g[5]);
    }
    let conds: Vec<(&str, &str, Vec<(&str, &str)>, i32)> = vec![
        ("healthy", "transparency", vec![], 0),
        ("LR1", "lead-pipe", vec![("updrs", "1")], 0),
        ("LR3", "lead-pipe", vec![("updrs", "3")], 0),
        ("CR1", "cogwheel", vec![("updrs", "1")], 0),
        ("CR3", "cogwheel", vec![("updrs", "3")], 0),
        ("SP1", "spasticity", vec![("mas", "1")], 1),
        ("SP3", "spasticity", vec![("mas", "3")], 1),
    ];
    let only = std::env::var("ONLY").ok();
    for (label, b, ch, dir) in conds {
        if only.as_deref().is_some_and(|o| o != label) {
            continue;
        }
        let mut row = format!("{label:8}");
        let mut peak = 0.0;
        for s in [
            (false, false, false),
            (true, false, false),
            (true, true, false),
            (true, true, true),
        ] {
            let (r, pk) = run(
                &p,
                Settings {
                    feedforward: s.0,
                    disturbance_observer: s.1,
                    high_gain: s.2,
                },
                b,
                &ch,
                dir,
            );
            peak = pk;
            row += &format!(" {r:7.3}");
        }
        eprintln!("{row}   peak {peak:.2}");
    }
}

#[test]
fn search() {
    let Ok(n) = std::env::var("SEARCH") else {
        return;
    };
    let n: usize = n.parse().unwrap();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/elbow-trainer.toml");
    let base = ElbowProfile::load(&Source::read(path).unwrap()).unwrap();
    let onset = std::env::var("ONSET").unwrap_or("0.0".into());
    let conds: Vec<(&str, &str, Vec<(&str, &str)>, i32)> = vec![
        ("healthy", "transparency", vec![], 0),
        ("LR1", "lead-pipe", vec![("updrs", "1")], 0),
        ("CR1", "cogwheel", vec![("updrs", "1")], 0),
        ("CR3", "cogwheel", vec![("updrs", "3")], 0),
        ("SP1", "spasticity", vec![("mas", "1")], 1),
        ("SP3", "spasticity", vec![("mas", "3")], 1),
    ];
    let mut seed: u64 = std::env::var("SEED")
        .map(|s| s.parse().unwrap())
        .unwrap_or(1);
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64) / ((1u64 << 53) as f64)
    };
    let mut best = (f64::INFINITY, String::new());
    for _ in 0..n {
        let lg = |r: f64, lo: f64, hi: f64| (lo.ln() + r * (hi.ln() - lo.ln())).exp();
        let g = [
            lg(rnd(), 5.0, 500.0),
            lg(rnd(), 10.0, 50000.0),
            lg(rnd(), 0.02, 1.5),
            lg(rnd(), 0.1, 40.0),
        ];
        let m = 1.3 + 1.7 * rnd();
        let mut p = base.clone();
        use tonus_config::{NonNegative, Positive};
        p.controller.velocity_kp_nms_per_rad = Positive::literal(g[0]);
        p.controller.velocity_ki_nm_per_rad = NonNegative::literal(g[1]);
        p.controller.torque_kp_rad_per_nms = Positive::literal(g[2]);
        p.controller.torque_ki_rad_per_nms2 = NonNegative::literal(g[3]);
        p.controller.torque_kp_high_gain_rad_per_nms = Positive::literal(g[2] * m);
        p.controller.torque_ki_high_gain_rad_per_nms2 = NonNegative::literal(g[3] * m);
        let mut worst: f64 = 0.0;
        let mut violations = 0;
        let mut desc = format!(
            "{:.1},{:.0},{:.3},{:.2},{:.3},{:.2}",
            g[0],
            g[1],
            g[2],
            g[3],
            g[2] * m,
            g[3] * m
        );
        for (label, b, ch, dir) in &conds {
            let mut ch = ch.clone();
            let o = onset.clone();
            let os: &'static str = Box::leak(o.into_boxed_str());
            if *b == "spasticity" {
                ch.push(("onset_s", os));
            }
            let mut prev = f64::INFINITY;
            let mut last = 0.0;
            let mut peak = 0.0;
            for s in [
                (false, false, false),
                (true, false, false),
                (true, true, false),
                (true, true, true),
            ] {
                let (r, pk) = run(
                    &p,
                    Settings {
                        feedforward: s.0,
                        disturbance_observer: s.1,
                        high_gain: s.2,
                    },
                    b,
                    &ch,
                    *dir,
                );
                if !(r < prev) {
                    violations += 1;
                }
                prev = r;
                last = r;
                peak = pk;
            }
            let pct = if peak > 0.1 {
                100.0 * last / peak
            } else {
                100.0 * last / 3.0
            };
            worst = worst.max(pct);
            desc += &format!(" {label}:{pct:.1}");
        }
        let score = worst + 5.0 * violations as f64;
        if score < best.0 {
            best = (score, desc.clone());
            eprintln!("score {score:.2} viol {violations} {desc}");
        }
    }
}
