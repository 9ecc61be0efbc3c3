//! `tonus bench soak --minutes 1 --chaos`, exactly as a user runs it: two
//! trainers in real time for a minute, recorded, swapped every few seconds,
//! faults injected into the first; the verdict must hold, and what it rests
//! on is checked here too.

mod common;

use common::Sandbox;

/// `tonus bench soak ARGS --json`, bounded; its report once the verdict held.
fn soak(sb: &Sandbox, args: &[&str], limit_s: u64) -> serde_json::Value {
    let mut c = sb.tonus();
    c.args(["bench", "soak"]).args(args).arg("--json");
    let out = common::run_bounded(
        c,
        std::time::Duration::from_secs(limit_s),
        "tonus bench soak",
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "no JSON ({e}): {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            common::stderr(&out)
        )
    });
    assert!(
        out.status.success() && v["verdict"]["holds"] == true,
        "{}\n{v:#}",
        v["verdict"]["line"]
    );
    v
}

#[test]
fn a_minute_of_chaos_loses_nothing_and_accounts_for_every_dropout() {
    let sb = Sandbox::new("soak");
    let v = soak(
        &sb,
        &["--minutes", "1", "--chaos", "--seed", "3", "--load", "1"],
        300,
    );
    let trainers = v["trainers"].as_array().unwrap();
    assert_eq!(trainers.len(), 2);
    for t in trainers {
        // A minute of cycles, every one recorded, no gaps.
        assert_eq!(t["cycles"], 60_000, "{t}");
        assert_eq!(t["recorded_states"], 60_000, "{t}");
        for (topic, gaps) in t["recording_gaps"].as_object().unwrap() {
            assert_eq!(gaps, 0, "{topic}");
        }
        // The warm-up swapped through all 17 targets, the schedule more.
        assert!(t["swaps_took_over"].as_u64().unwrap() >= 17, "{t}");
        assert_eq!(t["swaps_took_over"], t["swaps_asked"]);
        assert_eq!(t["intervals_match_recording"], true, "{t}");
        // Every process that ran through was followed.
        let roles: Vec<&str> = t["resources"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["role"].as_str().unwrap())
            .collect();
        assert_eq!(
            roles,
            ["behaviour-host", "controller", "driver", "recorder"]
        );
    }
    // The bystander is off only in the machine's stalls, each resumed by
    // its driver; its fall-backs the same.
    let dropouts = trainers[1]["dropouts"].as_array().unwrap();
    for x in dropouts {
        assert!(
            x["cause"].as_str().unwrap().starts_with("machine stall"),
            "{x}"
        );
        // Not the bench's label alone: an off dropout ended as a stall ends
        // (resumed by the driver itself, or, when the driver had resumed
        // three times in the ten seconds before, re-enabled by the
        // supervisor: a machine that stalls that often is not fit to run a
        // person alone), a fall-back is short (a stall, not a host that was
        // gone: the reference timeout's 20 ms, and under the driver's resume
        // window). The driver counts a resume at the cycle it began to ramp
        // back, inside its interval, against the cycle it would resume this
        // one, inside this interval: every resume it counted is an interval
        // that ended after 10 s before this one began.
        match x["kind"].as_str() {
            // Resumed, or cut short by the session's end as it was resuming.
            Some("off") if x["way_back"] == "resumed" || x["resuming_at_end"] == true => {}
            Some("off") => {
                let start = x["start_s"].as_f64().unwrap();
                // The driver's resumes in its intervals that ended after
                // 10 s before this one began, and in this one before its
                // budget ran out (a stall during a ramp back on goes on with
                // its interval, so an interval may hold several).
                let resumes = |y: &serde_json::Value| y["resumes"].as_u64().unwrap();
                let resumed_before = dropouts
                    .iter()
                    .filter(|y| y["kind"] == "off")
                    .filter(|y| {
                        let y_start = y["start_s"].as_f64().unwrap();
                        // One still open when the run ended lasts to its end.
                        let length_s = y["length_ms"]
                            .as_f64()
                            .map_or(f64::INFINITY, |ms| ms / 1000.0);
                        let y_end = y_start + length_s;
                        y_start < start && y_end > start - 10.0
                    })
                    .map(resumes)
                    .sum::<u64>()
                    + resumes(x);
                assert!(
                    x["way_back"] == "re-enabled"
                        && x["resume_budget_spent"] == true
                        && resumed_before >= 3,
                    "{x}: {resumed_before} resumed in the 10 s before"
                );
            }
            _ => assert!(x["length_ms"].as_f64().unwrap() < 250.0, "{x}"),
        }
    }
    // Faults came, each safe within its bound and recovered.
    let faults = v["faults"].as_array().unwrap();
    assert!(faults.len() >= 3, "{v:#}");
    for f in faults {
        assert_eq!(f["holds"], true, "{f}");
        assert!(f["safe_in"].as_f64().unwrap() <= f["bound"].as_f64().unwrap());
    }
    // Every dropout of the victim is the machine's or an injected fault's.
    for x in trainers[0]["dropouts"].as_array().unwrap() {
        let cause = x["cause"].as_str().unwrap();
        let injected = faults.iter().any(|f| f["fault"] == x["fault"]);
        assert!(
            cause.starts_with("machine stall")
                || (injected && ["fault", "restart", "e-stop"].contains(&cause)),
            "{x}"
        );
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
    let soak = common::shm_files_with_prefix(&format!("{}-soak.", sb.namespace));
    assert!(soak.is_empty(), "{soak:?}");
}

/// `tonus bench soak --minutes 0.5 --trainers 1`, no chaos: one trainer,
/// swapped on its schedule, nothing injected; the verdict holds on it alone.
#[test]
fn a_soak_without_chaos_swaps_one_trainer_and_injects_nothing() {
    let sb = Sandbox::new("soakcalm");
    let v = soak(&sb, &["--minutes", "0.5", "--trainers", "1"], 240);
    assert_eq!(v["chaos"], false, "{v}");
    assert_eq!(v["faults"], serde_json::json!([]), "{v}");
    let trainers = v["trainers"].as_array().unwrap();
    assert_eq!(trainers.len(), 1, "{v}");
    let t = &trainers[0];
    assert_eq!(t["cycles"], 30_000, "{t}");
    assert_eq!(t["recorded_states"], 30_000, "{t}");
    assert!(t["swaps_took_over"].as_u64().unwrap() >= 17, "{t}");
    assert_eq!(t["swaps_took_over"], t["swaps_asked"], "{t}");
    let left = common::shm_files_with_prefix(&format!("{}-soak.", sb.namespace));
    assert!(left.is_empty(), "{left:?}");
}
