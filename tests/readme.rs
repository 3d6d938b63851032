//! The README cannot drift: its `sh` blocks are a tutorial that this test runs, in order, with
//! the real binary and real COLMAP, in a scratch folder. Quick-start blocks (`sh quickstart`)
//! are checked against what CI runs; `sh docker` / `sh slurm` blocks (no Docker engine here;
//! Slurm is exercised through the same scripts by tests/slurm.rs) are checked for the files
//! and subcommands they name.

mod common;

use std::path::Path;
use std::process::Command;

struct Block {
    info: String,
    body: String,
    line: usize,
}

fn blocks(text: &str) -> Vec<Block> {
    let mut out = Vec::new();
    let mut cur: Option<Block> = None;
    for (i, line) in text.lines().enumerate() {
        if let Some(rest) = line.strip_prefix("```") {
            match cur.take() {
                Some(b) => out.push(b),
                None => cur = Some(Block { info: rest.trim().to_string(), body: String::new(), line: i + 1 }),
            }
        } else if let Some(b) = cur.as_mut() {
            b.body.push_str(line);
            b.body.push('\n');
        }
    }
    assert!(cur.is_none(), "README.md: unterminated code block");
    out
}

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap()
}

/// Commands of a block: non-empty, non-comment lines, with `\` continuations joined.
fn commands(body: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut acc = String::new();
    for line in body.lines() {
        let t = line.trim();
        if acc.is_empty() && (t.is_empty() || t.starts_with('#')) {
            continue;
        }
        if let Some(s) = t.strip_suffix('\\') {
            acc.push_str(s);
            acc.push(' ');
        } else {
            acc.push_str(t);
            out.push(std::mem::take(&mut acc));
        }
    }
    out
}

#[test]
fn quick_start_is_what_ci_runs() {
    let text = readme();
    let qs: Vec<Block> = blocks(&text).into_iter().filter(|b| b.info == "sh quickstart").collect();
    assert_eq!(qs.len(), 2, "README.md must have exactly two quick-start blocks (install + demo, tests)");
    let install = commands(&qs[0].body).join(" && ");
    assert!(
        install.contains("docker/install-deps.sh"),
        "first quick-start command must install dependencies: {install}"
    );
    assert!(install.contains(" demo"), "first quick-start command must run the demo: {install}");
    let test_cmds = commands(&qs[1].body);
    assert_eq!(test_cmds.len(), 1, "the test quick start is one command");
    let ci = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(".ci/run")).unwrap();
    let ci_cmds: Vec<&str> = ci.lines().map(str::trim).filter(|l| !l.starts_with('#')).collect();
    // After installing, the README's test command is, verbatim, a line of .ci/run. It requires
    // nothing a bare clone lacks (tests needing the fixtures or COLMAP skip with a notice);
    // .ci/run exports the VQ3D_REQUIRE_* variables itself, before that line, so that in CI they fail.
    let readme_test = &test_cmds[0];
    let tail = readme_test.rsplit("&&").next().unwrap().trim();
    assert!(!tail.contains("VQ3D_REQUIRE"), "the README's test command must pass on a bare clone: {tail}");
    let run = ci_cmds.iter().position(|l| *l == tail);
    assert!(run.is_some(), ".ci/run must run the README's test command `{tail}`");
    for var in ["VQ3D_REQUIRE_COLMAP=1", "VQ3D_REQUIRE_FIXTURES=1"] {
        let export = ci_cmds.iter().position(|l| l.starts_with("export ") && l.split_whitespace().any(|w| w == var));
        assert!(export.is_some_and(|e| e < run.unwrap()), ".ci/run must `export {var}` before `{tail}`");
    }
    assert!(readme_test.contains("docker/install-deps.sh"), "the test quick start must install what the tests need");
}

#[test]
fn docker_and_slurm_blocks_name_real_files_and_subcommands() {
    let text = readme();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut seen = 0;
    for b in blocks(&text).into_iter().filter(|b| b.info == "sh docker" || b.info == "sh slurm") {
        seen += 1;
        for cmd in commands(&b.body) {
            for word in cmd.split_whitespace() {
                if word.starts_with("docker/") {
                    assert!(root.join(word).exists(), "README.md line {}: {word} does not exist", b.line);
                }
            }
            // `docker run … IMAGE SUBCOMMAND …`: the word after the last `vq3d-colmap` (the image
            // or the binary) must be a subcommand; `docker build -t vq3d-colmap .` names no one.
            if let Some(pos) = cmd.rfind("vq3d-colmap ").filter(|_| !cmd.starts_with("docker build")) {
                let sub = cmd[pos + "vq3d-colmap ".len()..].split_whitespace().next().unwrap_or("");
                let out = common::run_bin([sub, "--help"]);
                assert!(out.status.success(), "README.md line {}: `{sub}` is not a subcommand", b.line);
            }
        }
    }
    assert!(seen >= 2, "README.md should show Docker and Slurm usage");
}

#[test]
fn readme_tutorial_runs() {
    if !common::require_colmap("readme_tutorial_runs") {
        return;
    }
    let text = readme();
    let script: Vec<String> = blocks(&text)
        .into_iter()
        .filter(|b| b.info == "sh")
        .map(|b| format!("# README.md line {}\n{}", b.line, b.body))
        .collect();
    assert!(script.len() >= 8, "README.md should have a runnable example per subcommand");
    let dir = tempfile::tempdir().unwrap();
    let bin_dir = common::bin().parent().unwrap().to_path_buf();
    let path = format!("{}:{}", bin_dir.display(), std::env::var("PATH").unwrap_or_default());
    let full = format!("set -euxo pipefail\n{}", script.join("\n"));
    std::fs::write(dir.path().join("tutorial.sh"), &full).unwrap();
    let out = Command::new("bash")
        .arg("tutorial.sh")
        .current_dir(dir.path())
        .env("PATH", path)
        .env("VQ3D_REPO", env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the README tutorial failed:\n--- stdout\n{}\n--- stderr\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
