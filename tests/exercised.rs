//! The list of what the suite runs as a user would (tests/exercised.toml),
//! checked against what there is: every command in `tonus --help` (and each
//! subcommand's), every shipped file under profiles/ and examples/ (their
//! READMEs aside), each with a test function that holds the command's words
//! or the file's name (itself, or a helper of its file that it calls). A
//! new command or file without a test fails here.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The subcommands `tonus WORDS --help` lists (`help` aside).
fn subcommands(words: &[&str]) -> Vec<String> {
    let mut args: Vec<&str> = words.to_vec();
    args.push("--help");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tonus"))
        .args(&args)
        .output()
        .unwrap();
    assert!(out.status.success(), "tonus {args:?}");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let Some((_, rest)) = text.split_once("Commands:\n") else {
        return Vec::new();
    };
    rest.lines()
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .map(str::to_string)
        .collect()
}

/// Every command path with no subcommands of its own ("run", "bench faults").
fn commands(prefix: &[String], out: &mut BTreeSet<String>) {
    let words: Vec<&str> = prefix.iter().map(String::as_str).collect();
    let subs = subcommands(&words);
    if subs.is_empty() && !prefix.is_empty() {
        out.insert(prefix.join(" "));
    }
    for s in subs {
        let mut p = prefix.to_vec();
        p.push(s);
        commands(&p, out);
    }
}

fn shipped(dir: &Path, root: &Path, out: &mut BTreeSet<String>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            shipped(&p, root, out);
        } else if p.file_name().is_some_and(|n| n != "README.md") {
            out.insert(p.strip_prefix(root).unwrap().display().to_string());
        }
    }
}

/// Each function of a test file: name → body.
fn functions(text: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut rest = text;
    while let Some(at) = rest.find("fn ") {
        let after = &rest[at + 3..];
        let name: String = after
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let Some(open) = after.find('{') else { break };
        let (mut depth, mut end) = (0usize, open);
        for (i, c) in after[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + i;
                        break;
                    }
                }
                _ => {}
            }
        }
        if !name.is_empty() {
            out.insert(name, after[open..=end].to_string());
        }
        rest = &after[open..];
    }
    out
}

/// Does `body` hold the string literals `words`, one after another?
fn holds_words(body: &str, words: &[&str]) -> bool {
    let literal = |w: &str| format!("\"{w}\"");
    body.match_indices(&literal(words[0])).any(|(at, first)| {
        let mut rest = &body[at + first.len()..];
        words[1..].iter().all(|w| {
            let t = rest.trim_start().trim_start_matches(',').trim_start();
            match t.strip_prefix(&literal(w)) {
                Some(r) => {
                    rest = r;
                    true
                }
                None => false,
            }
        })
    })
}

#[test]
fn every_command_and_shipped_file_has_a_test_that_runs_it() {
    let root = common::root();
    let list: toml::Table = std::fs::read_to_string(root.join("tests/exercised.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let listed = |table: &str| -> BTreeMap<String, String> {
        list[table]
            .as_table()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
            .collect()
    };
    let (listed_commands, listed_files) = (listed("commands"), listed("files"));

    let mut cli = BTreeSet::new();
    commands(&[], &mut cli);
    assert!(cli.len() > 20, "{cli:?}");
    let mut files = BTreeSet::new();
    for dir in ["profiles", "examples"] {
        shipped(&root.join(dir), &root, &mut files);
    }
    let keys = |m: &BTreeMap<String, String>| m.keys().cloned().collect::<BTreeSet<_>>();
    assert_eq!(
        keys(&listed_commands),
        cli,
        "tests/exercised.toml [commands] against `tonus --help`: add the new, remove the gone"
    );
    assert_eq!(
        keys(&listed_files),
        files,
        "tests/exercised.toml [files] against profiles/ and examples/"
    );

    let mut sources: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let mut body_of = |entry: &str| -> (String, BTreeMap<String, String>) {
        let (file, function) = entry
            .split_once("::")
            .unwrap_or_else(|| panic!("{entry}: write file.rs::function"));
        let fns = sources
            .entry(file.to_string())
            .or_insert_with(|| {
                let path = root.join("tests").join(file);
                functions(
                    &std::fs::read_to_string(&path)
                        .unwrap_or_else(|e| panic!("{entry}: {}: {e}", path.display())),
                )
            })
            .clone();
        let body = fns
            .get(function)
            .unwrap_or_else(|| panic!("{entry}: no function {function} in tests/{file}"))
            .clone();
        (body, fns)
    };
    // The function, or a helper of its file that it calls.
    let holds = |body: &str, fns: &BTreeMap<String, String>, says: &dyn Fn(&str) -> bool| {
        says(body)
            || fns
                .iter()
                .filter(|(n, _)| body.contains(&format!("{n}(")))
                .any(|(_, b)| says(b))
    };
    for (command, entry) in &listed_commands {
        let (body, fns) = body_of(entry);
        let words: Vec<&str> = command.split(' ').collect();
        assert!(
            holds(&body, &fns, &|b| holds_words(b, &words)),
            "{entry} does not run `tonus {command}` (no {words:?} in it)"
        );
    }
    for (file, entry) in &listed_files {
        let (body, fns) = body_of(entry);
        let path = Path::new(file);
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let stem = path.file_stem().unwrap().to_string_lossy().to_string();
        let folder = path.parent().unwrap().display().to_string();
        let names_it = |b: &str| {
            b.contains(&name)
                || b.contains(&format!("\"{stem}\""))
                || b.contains(&format!("\"{folder}\""))
        };
        assert!(
            holds(&body, &fns, &names_it),
            "{entry} does not name {file} (nor {stem:?}, nor {folder:?})"
        );
    }
}
