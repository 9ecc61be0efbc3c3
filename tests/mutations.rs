//! A seeded mutation test over every shipped profile and session: truncated
//! files, deleted and duplicated keys and tables, swapped types, huge, tiny,
//! zero, negative, NaN and infinite numbers, garbage bytes, deep nesting.
//!
//! - `tonus check` never panics or hangs, and every refusal names the line
//!   (and, in a file that is TOML, the key) with short numbers;
//! - every accepted case runs 0.5 s in lockstep without a panic: its report
//!   is finite, or the run stopped on a device fault and exited non-zero
//!   (`check` accepted it, so nothing else may refuse it);
//! - nothing is left in /dev/shm.

mod common;

use common::Sandbox;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

/// How many mutated files are checked, and how many accepted ones are run.
const CASES: usize = 600;
const RUNS: usize = 80;
const SEED: u64 = 0x007e_570f_700e;

/// splitmix64: a small, fixed generator, so every CI run sees the same cases.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

const NUMBERS: [&str; 14] = [
    "1e308",
    "-1e308",
    "1e-300",
    "-1e-300",
    "0",
    "0.0",
    "-1",
    "-0.0",
    "nan",
    "inf",
    "-inf",
    "1e12",
    "123456789.123",
    "4294967296",
];
const VALUES: [&str; 7] = [
    "\"word\"",
    "true",
    "[1, 2]",
    "{ a = 1 }",
    "\"\"",
    "[]",
    "1979-05-27T07:32:00Z",
];

/// One mutation of `text`, and what it was.
fn mutate(text: &str, rng: &mut Rng) -> (String, String) {
    let lines: Vec<&str> = text.lines().collect();
    let keyed: Vec<usize> = (0..lines.len())
        .filter(|&i| {
            let l = lines[i].trim_start();
            !l.starts_with('#') && !l.starts_with('[') && l.contains('=')
        })
        .collect();
    let tables: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].trim_start().starts_with('['))
        .collect();
    let numeric: Vec<usize> = keyed
        .iter()
        .copied()
        .filter(|&i| {
            let v = value_of(lines[i]);
            v.parse::<f64>().is_ok()
                || v.starts_with('[') && v.contains(|c: char| c.is_ascii_digit())
        })
        .collect();
    let with = |i: usize, line: String| -> String {
        let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        out[i] = line;
        out.join("\n") + "\n"
    };
    let without = |i: usize| -> String {
        let mut out: Vec<&str> = lines.clone();
        out.remove(i);
        out.join("\n") + "\n"
    };
    match rng.below(10) {
        0 => {
            let mut at = rng.below(text.len());
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            (text[..at].to_string(), format!("truncated at byte {at}"))
        }
        1 if !keyed.is_empty() => {
            let i = *rng.pick(&keyed);
            (without(i), format!("deleted line {}", i + 1))
        }
        2 if !keyed.is_empty() => {
            let i = *rng.pick(&keyed);
            let mut out: Vec<&str> = lines.clone();
            out.insert(i, lines[i]);
            (out.join("\n") + "\n", format!("duplicated line {}", i + 1))
        }
        3 if !tables.is_empty() => {
            let i = *rng.pick(&tables);
            if rng.below(2) == 0 {
                (without(i), format!("deleted table header line {}", i + 1))
            } else {
                let mut out: Vec<&str> = lines.clone();
                out.push(lines[i]);
                (
                    out.join("\n") + "\n",
                    format!("duplicated table {}", lines[i]),
                )
            }
        }
        4 if !keyed.is_empty() => {
            let i = *rng.pick(&keyed);
            let v = rng.pick(&VALUES);
            (
                with(i, format!("{} = {v}", key_of(lines[i]))),
                format!("line {}: {v}", i + 1),
            )
        }
        5..=7 if !numeric.is_empty() => {
            let i = *rng.pick(&numeric);
            let n = rng.pick(&NUMBERS);
            let old = value_of(lines[i]);
            let new = if old.starts_with('[') {
                // One element of a list.
                let items: Vec<&str> = old
                    .trim_matches(|c| c == '[' || c == ']')
                    .split(',')
                    .collect();
                let k = rng.below(items.len());
                let items: Vec<String> = items
                    .iter()
                    .enumerate()
                    .map(|(j, x)| {
                        if j == k {
                            n.to_string()
                        } else {
                            x.trim().to_string()
                        }
                    })
                    .collect();
                format!("[{}]", items.join(", "))
            } else {
                n.to_string()
            };
            (
                with(i, format!("{} = {new}", key_of(lines[i]))),
                format!("line {}: {new}", i + 1),
            )
        }
        8 => {
            let mut at = rng.below(text.len());
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            let garbage: Vec<u8> = (0..1 + rng.below(8)).map(|_| rng.next() as u8).collect();
            let mut bytes = text.as_bytes()[..at].to_vec();
            bytes.extend(&garbage);
            bytes.extend(&text.as_bytes()[at..]);
            (
                String::from_utf8_lossy(&bytes).into_owned(),
                format!("garbage {garbage:?} at byte {at}"),
            )
        }
        _ => {
            let depth = 64 + rng.below(512);
            (
                format!(
                    "{text}\nnested = {}{}\n",
                    "[".repeat(depth),
                    "]".repeat(depth)
                ),
                format!("nested {depth} deep"),
            )
        }
    }
}

fn key_of(line: &str) -> &str {
    line.split_once('=').map_or(line, |(k, _)| k.trim())
}

fn value_of(line: &str) -> &str {
    let v = line.split_once('=').map_or("", |(_, v)| v);
    v.split('#').next().unwrap_or("").trim()
}

/// The shipped robots and the session that runs each.
const ROBOTS: [(&str, &str); 4] = [
    ("elbow-trainer.toml", "sessions/demo.toml"),
    ("mr-sea.toml", "sessions/mr-sea.toml"),
    ("elbow-pendulum.toml", "sessions/elbow-assistance.toml"),
    ("nesm-gamma.toml", "sessions/nesm-transparency.toml"),
];
const SESSIONS: [&str; 5] = [
    "sessions/demo.toml",
    "sessions/mr-sea.toml",
    "sessions/mr-sea-wall.toml",
    "sessions/elbow-assistance.toml",
    "sessions/nesm-transparency.toml",
];

fn copy_profiles(to: &Path) {
    let from = common::root().join("profiles");
    std::fs::create_dir_all(to.join("sessions")).unwrap();
    for (p, _) in ROBOTS {
        std::fs::copy(from.join(p), to.join(p)).unwrap();
    }
    for s in SESSIONS {
        std::fs::copy(from.join(s), to.join(s)).unwrap();
    }
}

/// A refusal names the file and a line, a key where the file is TOML, and
/// prints numbers with at most six significant digits.
#[track_caller]
fn assert_good_refusal(file: &Path, text: &str, err: &str, what: &str) {
    let name = file.display().to_string();
    assert!(!err.contains("panicked"), "{what}: a panic:\n{err}");
    let whole_file = text.trim().is_empty() || text.contains('\u{fffd}');
    if !whole_file {
        let located = err.lines().any(|l| {
            l.strip_prefix(&format!("{name}:"))
                .and_then(|rest| rest.split(':').next())
                .and_then(|n| n.parse::<usize>().ok())
                .is_some_and(|n| n >= 1)
        });
        assert!(
            located,
            "{what}: no line in the refusal:\n{err}\n--- file:\n{text}"
        );
        // A file with neither table has no key to name (it used to read "key ``").
        if text.parse::<toml::Table>().is_ok() && !err.contains("neither a profile") {
            assert!(err.contains('`'), "{what}: no key in the refusal:\n{err}");
        }
    }
    // The file's own line, quoted back (`  16 | key = 4294967296`), is the
    // user's text, not a number the message prints.
    let dir = file.parent().unwrap().display().to_string();
    let message: String = err
        .lines()
        .filter(|l| {
            l.trim_start()
                .split_once(" | ")
                .is_none_or(|(n, _)| n.trim().parse::<usize>().is_err())
        })
        .collect::<Vec<_>>()
        .join("\n");
    // A value quoted back in backticks (`123456789.123`, as the TOML parser
    // echoes a wrong type) is the user's too.
    let message: String = message
        .split('`')
        .enumerate()
        .filter(|(i, part)| i % 2 == 0 || part.trim().parse::<f64>().is_err())
        .map(|(_, part)| part)
        .collect::<Vec<_>>()
        .join("`");
    common::assert_short_numbers(&message.replace(&name, "FILE").replace(&dir, "DIR"));
}

/// A run of an accepted case: finite, or a device fault that failed the run
/// (`true`).
#[track_caller]
fn assert_good_run(out: &Output, what: &str) -> bool {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{what}: a panic:\n{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{what}: no report ({e}):\n{err}"));
    let faulted = v["trainers"]
        .as_array()
        .unwrap_or_else(|| panic!("{what}: a report without trainers: {v}\n{err}"))
        .iter()
        .any(|t| t["driver"]["device_fault"].is_object());
    if faulted {
        assert!(!out.status.success(), "{what}: a device fault, exit 0");
        assert!(
            v["incidents"]
                .as_array()
                .unwrap_or_else(|| panic!("{what}: a device fault, no incidents: {v}\n{err}"))
                .iter()
                .any(|i| i["what"].as_str().unwrap_or("").contains("device fault")),
            "{what}: no incident: {v}"
        );
        return true;
    }
    assert!(
        out.status.success(),
        "{what}: check accepted it, run refused it:\n{err}"
    );
    for t in v["trainers"].as_array().unwrap() {
        let d = &t["driver"];
        for k in ["p50", "p99", "max"] {
            assert!(d["latency_us"][k].is_f64(), "{what}: latency {k}: {v}");
        }
        let joints = d["joints"]
            .as_array()
            .unwrap_or_else(|| panic!("{what}: a driver report without joints: {v}\n{err}"));
        for j in joints {
            for k in ["position_min", "position_max", "effort_peak"] {
                assert!(j[k].is_f64(), "{what}: joint {k} is not finite: {j}");
            }
            // And physical: no joint of these robots gets 100 rad (or m) far.
            for k in ["position_min", "position_max"] {
                let x = j[k].as_f64().unwrap_or(f64::NAN);
                assert!(x.abs() < 100.0, "{what}: joint {k} = {x}, exit 0: {j}");
            }
        }
        let rmse = t["controller"]["rmse_nm"]
            .as_array()
            .unwrap_or_else(|| panic!("{what}: no controller report: {v}\n{err}"));
        for r in rmse {
            assert!(r.is_f64(), "{what}: RMSE not finite: {v}");
        }
    }
    false
}

#[test]
fn mutated_profiles_and_sessions_never_panic_hang_or_lie() {
    let sb = Sandbox::new("mut");
    let profiles = sb.dir.join("p");
    copy_profiles(&profiles);
    let mut rng = Rng(SEED);
    let mut accepted: Vec<(PathBuf, String)> = Vec::new();
    let (mut refused, mut checked) = (0, 0);
    for case in 0..CASES {
        // Every shipped file in turn, then the mutation.
        let k = case % (ROBOTS.len() + SESSIONS.len());
        let (original, session_of) = if k < ROBOTS.len() {
            (ROBOTS[k].0, Some(ROBOTS[k].1))
        } else {
            (SESSIONS[k - ROBOTS.len()], None)
        };
        let text = std::fs::read_to_string(profiles.join(original)).unwrap();
        let (mutated, how) = mutate(&text, &mut rng);
        let folder = Path::new(original).parent().unwrap();
        let file = profiles.join(folder).join(format!("m{case}.toml"));
        std::fs::write(&file, &mutated).unwrap();
        let what = format!("case {case} ({original}, {how})");
        let mut cmd = sb.tonus();
        cmd.arg("check").arg(&file);
        let out = common::run_bounded(cmd, Duration::from_secs(30), &what);
        checked += 1;
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(
            matches!(out.status.code(), Some(0 | 1)),
            "{what}: check ended with {:?}:\n{err}",
            out.status
        );
        if !out.status.success() {
            refused += 1;
            assert_good_refusal(&file, &mutated, &err, &what);
            continue;
        }
        // A profile runs through its robot's session.
        let runnable = match session_of {
            Some(session) => {
                let s = std::fs::read_to_string(profiles.join(session)).unwrap();
                let line = s.lines().find(|l| l.starts_with("profile")).unwrap();
                let path = profiles
                    .join("sessions")
                    .join(format!("m{case}-session.toml"));
                std::fs::write(
                    &path,
                    s.replace(line, &format!("profile = \"../m{case}.toml\"")),
                )
                .unwrap();
                path
            }
            None => file.clone(),
        };
        accepted.push((runnable, what));
    }
    assert!(
        refused > CASES / 4 && accepted.len() >= RUNS,
        "{refused} of {checked} refused"
    );
    let mut faulted = 0;
    for (file, what) in accepted.iter().take(RUNS) {
        let mut cmd = sb.tonus();
        cmd.arg("run")
            .arg(file)
            .args(["--lockstep", "--duration", "0.5", "--json"]);
        let out = common::run_bounded(cmd, Duration::from_secs(60), what);
        faulted += usize::from(assert_good_run(&out, what));
        assert!(
            sb.shm_files().is_empty(),
            "{what}: left {:?}",
            sb.shm_files()
        );
    }
    eprintln!(
        "{checked} mutated files: {refused} refused, {} accepted; {} run, {faulted} of them stopped on a device fault",
        accepted.len(),
        RUNS.min(accepted.len())
    );
    // The runs include blown-up physics, or they prove nothing about it.
    assert!(faulted > 0, "no accepted case diverged");
}
