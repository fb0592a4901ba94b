//! `shoal check`: mission files are validated, every error reported, nothing run.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common::{root, shared, Scratch};

fn check(files: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .arg("check")
        .args(files)
        .current_dir(root())
        .output()
        .unwrap()
}

fn good() -> String {
    fs::read_to_string(root().join("configs/paper/fig2-constrained.toml")).unwrap()
}

#[test]
fn a_syntax_error_names_its_line_and_column() {
    let _g = shared();
    let s = Scratch::new("check-syntax");
    let f = s.path("m.toml");
    fs::write(&f, "name = \"x\"\nduration_s = 10.0\nseed = = 3\n").unwrap();
    let o = check(&[&f]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("{}:3:8: not valid TOML", f.display())),
        "{err}"
    );
    assert!(o.stdout.is_empty());
}

#[test]
fn a_misspelt_key_names_its_line_and_column() {
    let _g = shared();
    let s = Scratch::new("check-key");
    let f = s.path("m.toml");
    let text = good().replace("offset = {", "offest = {");
    let line = text.lines().position(|l| l.starts_with("offest")).unwrap() + 1;
    fs::write(&f, &text).unwrap();
    let o = check(&[&f]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "{}:{line}:1: vehicle[1].offest: unknown key (expected one of:",
            f.display()
        )),
        "{err}"
    );
}

#[test]
fn five_semantic_errors_are_all_reported() {
    let _g = shared();
    let s = Scratch::new("check-five");
    let f = s.path("m.toml");
    let text = good()
        .replace("leader = \"auv1\"", "leader = \"auv9\"")
        .replace("period_s = 20.0", "period_s = -20.0")
        .replace("speed_mps = 1.5", "speed_mps = 0.0")
        .replace("duration_s = ", "duration_s = 1e9 #")
        .replace("id = \"auv2\"", "id = \"auv 2\"");
    fs::write(&f, &text).unwrap();
    let o = check(&[&f]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let file = f.display().to_string();
    for expected in [
        "vehicle[1].leader: no vehicle \"auv9\"",
        "channel.period_s: must be positive",
        "vehicle[0].speed_mps: must be positive",
        "duration_s: at most 167000 s",
        "vehicle[1].id: \"auv 2\" must be",
    ] {
        assert!(
            err.contains(&format!("{file}: {expected}")),
            "{expected}: {err}"
        );
    }
    assert!(
        err.lines().filter(|l| l.starts_with("error: ")).count() >= 5,
        "{err}"
    );
}

#[test]
fn every_shipped_mission_checks_ok_and_one_bad_file_fails_the_lot() {
    let _g = shared();
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "toml") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(&root().join("configs"), &mut files);
    files.sort();
    assert!(files.len() > 5, "{files:?}");
    let refs: Vec<&Path> = files.iter().map(PathBuf::as_path).collect();
    let o = check(&refs);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in &files {
        assert!(out.contains(&format!("{}: ok", f.display())), "{out}");
    }
    let s = Scratch::new("check-mixed");
    let bad = s.path("bad.toml");
    fs::write(&bad, "name = \"x\"\n").unwrap();
    let o = check(&[refs[0], &bad]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("{}: ok", files[0].display())));
}
