//! The house's rules, measured: what a robot's crate and the station depend
//! on, how much of the command-line crate is glue, how long a runtime
//! function may grow, and that the repository points only inside itself.

mod common;

use common::root;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The crates `package` depends on (normal dependencies, with `args`), as
/// `cargo tree` prints them.
fn tree(package: &str, args: &[&str]) -> Vec<String> {
    let out = common::cargo()
        .current_dir(root())
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
            "-p",
        ])
        .arg(package)
        .args(args)
        .output()
        .expect("running cargo tree");
    assert!(
        out.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(String::from))
        .collect()
}

#[test]
fn a_robots_crate_without_its_bench_needs_no_supervisor_plotters_or_clap() {
    let deps = tree("tonus-elbow-trainer", &[]);
    assert!(deps.iter().any(|d| d == "tonus-device"), "{deps:?}");
    for no in ["tonus-supervisor", "plotters", "clap"] {
        assert!(!deps.iter().any(|d| d == no), "{no} in {deps:?}");
    }
    // With it, the bench has what it needs (the check above can fail).
    let bench = tree("tonus-elbow-trainer", &["--features", "bench"]);
    assert!(bench.iter().any(|d| d == "tonus-supervisor"), "{bench:?}");
}

#[test]
fn the_station_without_its_zenoh_feature_has_no_zenoh() {
    let off = tree("tonus-station", &["--no-default-features"]);
    assert!(off.iter().any(|d| d == "axum"), "{off:?}");
    assert!(!off.iter().any(|d| d.starts_with("zenoh")), "{off:?}");
    let on = tree("tonus-station", &[]);
    assert!(on.iter().any(|d| d == "zenoh"), "{on:?}");
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                todo.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().count()
}

#[test]
fn the_command_line_crate_is_glue() {
    let src: usize = rust_files(&root().join("src"))
        .iter()
        .map(|p| lines(p))
        .sum();
    assert!(src <= 2_500, "src/ has {src} lines (at most 2,500)");
    let main = lines(&root().join("src/main.rs"));
    assert!(main <= 400, "src/main.rs has {main} lines (at most 400)");
}

/// The functions of rustfmt'd `text` longer than `max` lines: (line, name,
/// length). A function runs from its `fn` line to the first line after it
/// that closes a brace at the same indentation.
fn long_functions(text: &str, max: usize) -> Vec<(usize, String, usize)> {
    let all: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in all.iter().enumerate() {
        let t = line.trim_start();
        let indent = line.len() - t.len();
        let Some(at) = t.find("fn ") else { continue };
        let head = &t[..at];
        let words_before_fn = head.split_whitespace().all(|w| {
            matches!(
                w,
                "pub" | "pub(crate)" | "pub(super)" | "async" | "const" | "unsafe"
            ) || w.starts_with("extern")
        });
        if !words_before_fn || t.ends_with(';') {
            continue;
        }
        let name: String = t[at + 3..]
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let close = " ".repeat(indent) + "}";
        if let Some(end) = all[i + 1..]
            .iter()
            .position(|l| l.starts_with(&close) && l.len() == indent + 1)
        {
            let length = end + 2;
            if length > max {
                out.push((i + 1, name, length));
            }
        }
    }
    out
}

#[test]
fn no_runtime_function_is_longer_than_150_lines() {
    // The rule finds a long function (it can fail).
    let long = format!("fn f() {{\n{}}}\n", "    x();\n".repeat(160));
    assert_eq!(long_functions(&long, 150), vec![(1, "f".into(), 162)]);
    let mut found = Vec::new();
    for p in rust_files(&root().join("runtime")) {
        let text = std::fs::read_to_string(&p).unwrap();
        for (line, name, length) in long_functions(&text, 150) {
            found.push(format!("{}:{line} {name} ({length} lines)", p.display()));
        }
    }
    assert!(found.is_empty(), "longer than 150 lines: {found:#?}");
}

#[test]
fn nothing_in_the_repository_points_outside_it() {
    let out = Command::new("git")
        .current_dir(root())
        .args(["ls-files"])
        .output()
        .expect("git ls-files");
    // The team's own files, which a clone does not have (spelled so that
    // this file does not name them itself).
    let outside: Vec<String> = ["SPEC", "DESIGN", "STYLE"]
        .iter()
        .map(|n| format!("{n}.md"))
        .chain([["..", "shared"].join("/")])
        .collect();
    let mut found = Vec::new();
    for f in String::from_utf8_lossy(&out.stdout).lines() {
        let Ok(text) = std::fs::read_to_string(root().join(f)) else {
            continue;
        };
        for (n, l) in text.lines().enumerate() {
            if outside.iter().any(|w| l.contains(w.as_str())) {
                found.push(format!("{f}:{}: {}", n + 1, l.trim()));
            }
        }
    }
    assert!(!out.stdout.is_empty(), "git ls-files listed nothing");
    assert!(found.is_empty(), "{found:#?}");
}
