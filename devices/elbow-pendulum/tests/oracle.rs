//! Sec. II-G's processing against an independent oracle: the Butterworth
//! designs and forward-backward filtering against scipy.signal's butter and
//! filtfilt, the rank-sum test against scipy.stats.ranksums. The oracle is
//! installed by scripts/setup-oracles (pinned); the test fails, saying so,
//! when it is missing.

use std::path::PathBuf;
use std::process::Command;
use tonus_control::offline::{butter_lowpass, filtfilt};
use tonus_elbow_pendulum::analysis::ranksums;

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

/// A deterministic pseudo-random sequence in [−1, 1).
fn noise(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

#[test]
fn filters_and_rank_sums_match_scipy() {
    let fs = 1000.0;
    // A swing with a drifting offset, a harmonic and sensor noise.
    let n = 60000;
    let e = noise(n, 7);
    let x: Vec<f64> = (0..n)
        .map(|k| {
            let t = k as f64 / fs;
            0.05 * (0.03 * t).sin() + 0.4 * (5.9 * t).sin() + 0.03 * (17.7 * t).sin() + 0.002 * e[k]
        })
        .collect();
    let filters: Vec<serde_json::Value> = [4.0, 0.1]
        .iter()
        .map(|&fc| {
            let tf = butter_lowpass(3, fc, fs);
            let y = filtfilt(&tf, &x);
            serde_json::json!({"order": 3, "cutoff_hz": fc, "b": tf.b, "a": tf.a, "y": y})
        })
        .collect();
    let a = noise(40, 1)
        .iter()
        .map(|v| 5.9 + 0.05 * v)
        .collect::<Vec<_>>();
    let b = noise(35, 2)
        .iter()
        .map(|v| 5.95 + 0.05 * v)
        .collect::<Vec<_>>();
    let ties = [1.0, 2.0, 2.0, 3.0, 3.0, 3.0, 7.0];
    let ties2 = [2.0, 3.0, 4.0, 4.0, 9.0];
    let tests: Vec<serde_json::Value> = [
        (&a[..], &b[..]),
        (&ties[..], &ties2[..]),
        (&b[..], &a[..10]),
    ]
    .iter()
    .map(|(x, y)| {
        let (z, p) = ranksums(x, y);
        serde_json::json!({"x": x, "y": y, "z": z, "p": p})
    })
    .collect();
    let doc = serde_json::json!({"fs_hz": fs, "x": x, "filters": filters, "ranksums": tests});
    let path =
        std::env::temp_dir().join(format!("tonus-offline-oracle-{}.json", std::process::id()));
    std::fs::write(&path, doc.to_string()).unwrap();
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scripts/oracles/check_offline.py");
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
