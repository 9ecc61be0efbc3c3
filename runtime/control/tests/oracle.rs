//! The discretized filters of the task trainer's disturbance observer (eqs.
//! 14-15), the observer loop and the differentiators, against an independent
//! oracle: scipy's discretization and python-control's loop algebra, within
//! 1e-8 (relative) up to 50 Hz at 1 kHz. The oracle is installed by scripts/setup-oracles (pinned); the test
//! fails, saying so, when it is missing.

use std::path::PathBuf;
use std::process::Command;
use tonus_control::{Biquad, Differentiator, Dob, Tf2};

const DT: f64 = 1e-3;

fn python() -> PathBuf {
    if let Ok(p) = std::env::var("TONUS_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    assert!(
        venv.exists(),
        "the Python oracle is missing: run scripts/setup-oracles (or scripts/test), or set TONUS_PYTHON"
    );
    venv
}

fn freqs() -> Vec<f64> {
    (1..=100).map(|k| k as f64 * 0.5).collect()
}

/// Gain and phase of a linear loop at `f`, by simulation and correlation over whole periods.
fn measure(f: f64, mut step: impl FnMut(f64) -> f64) -> (f64, f64) {
    let w = 2.0 * std::f64::consts::PI * f;
    let periods = (f * 8.0).ceil().max(8.0);
    let settle = 4000;
    let n = (periods / f / DT).round() as usize;
    let (mut re, mut im) = (0.0, 0.0);
    for k in 0..settle + n {
        let t = k as f64 * DT;
        let y = step((w * t).sin());
        if k >= settle {
            re += y * (w * t).sin();
            im += y * (w * t).cos();
        }
    }
    // y ≈ |H| sin(wt + φ): correlations give |H| cos φ and |H| sin φ (times n/2).
    (2.0 * re / n as f64, 2.0 * im / n as f64)
}

#[test]
fn observer_filters_and_loop_match_scipy_and_python_control() {
    let pn = Tf2::second_order(2524.0, 13.0, 2524.0);
    let q = Tf2::second_order(8883.0, 133.3, 8883.0);
    let dob = Dob::new(pn, q, DT);
    let pn_z = Biquad::zoh(pn.num, pn.den, DT);
    let warp = (8883.0f64).sqrt() / (2.0 * std::f64::consts::PI);
    let k = 8883.0 / 2524.0;
    let response = |b: &Biquad| -> Vec<[f64; 2]> {
        freqs()
            .iter()
            .map(|&f| {
                let (re, im) = b.response(f, DT);
                [re, im]
            })
            .collect()
    };
    let filters = serde_json_like(&[
        ("q", "zoh", q.num, q.den, 0.0, response(&dob.q)),
        (
            "pinv_q",
            "tustin",
            [k * 1.0, k * 13.0, k * 2524.0],
            q.den,
            warp,
            response(&dob.pinv_q),
        ),
        ("pn", "zoh", pn.num, pn.den, 0.0, response(&pn_z)),
    ]);
    // The observer around the nominal plant, simulated.
    let u_to_y: Vec<[f64; 2]> = freqs()
        .iter()
        .map(|&f| {
            let (mut d, mut p) = (dob, pn_z);
            d.reset();
            p.reset();
            // y_k is the plant's output after the commands up to k−1 (what the
            // driver measures at tick k); then u_k is computed and applied.
            let (re, im) = measure(f, |u_ref| {
                let y = p.next_output();
                let u = d.step(u_ref, y);
                p.step(u);
                y
            });
            [re, im]
        })
        .collect();
    let d_to_y: Vec<[f64; 2]> = freqs()
        .iter()
        .map(|&f| {
            let (mut d, mut p) = (dob, pn_z);
            d.reset();
            p.reset();
            let (re, im) = measure(f, |dist| {
                let y = p.next_output();
                let u = d.step(0.0, y);
                p.step(u + dist);
                y
            });
            [re, im]
        })
        .collect();
    // The differentiators (sensor estimates and the task trainer's
    // feedforward): velocity output per measured position, simulated.
    let differentiators: Vec<String> = [(30.0, 0.707), (150.0, 0.707), (25.0, 0.707)]
        .iter()
        .map(|&(hz, zeta)| {
            let resp: Vec<[f64; 2]> = freqs()
                .iter()
                .map(|&f| {
                    let mut d = Differentiator::new(hz, zeta, DT);
                    let (re, im) = measure(f, |u| d.step(u).1);
                    [re, im]
                })
                .collect();
            format!("{{\"cutoff_hz\": {hz}, \"zeta\": {zeta}, \"velocity\": {resp:?}}}")
        })
        .collect();
    let json = format!(
        "{{\"dt\": {DT}, \"freqs_hz\": {:?}, \"filters\": [{filters}], \"loops\": {{\"u_to_y\": {:?}, \"d_to_y\": {:?}}}, \"differentiators\": [{}]}}",
        freqs(),
        u_to_y,
        d_to_y,
        differentiators.join(", ")
    );
    let path = std::env::temp_dir().join(format!("tonus-oracle-{}.json", std::process::id()));
    std::fs::write(&path, json).unwrap();
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scripts/oracles/check_filters.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(&path)
        .output()
        .expect("running the Python oracle");
    let _ = std::fs::remove_file(&path);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    assert!(out.status.success(), "oracle disagrees or failed:\n{text}");
}

type Filter<'a> = (&'a str, &'a str, [f64; 3], [f64; 3], f64, Vec<[f64; 2]>);

fn serde_json_like(filters: &[Filter]) -> String {
    filters
        .iter()
        .map(|(name, method, num, den, warp, resp)| {
            format!(
                "{{\"name\": \"{name}\", \"method\": \"{method}\", \"num\": {num:?}, \"den\": {den:?}, \"warp_hz\": {warp}, \"response\": {resp:?}}}"
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}
