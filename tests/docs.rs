//! The documentation cannot drift from the code, nor turn back into a log:
//! - every option a synopsis in `docs/` names is an option of that subcommand's `--help`, and
//!   every option of `--help` is in the subcommand's synopsis; every subcommand has one;
//! - README.md stays a page a user reads (≤ 350 lines, no paragraph over 150 words) and
//!   docs/reconstruct.md a reference (≤ 500 lines); dated runs go to docs/benchmarks/history.md;
//! - every tuned constant of `chunked/heuristics.rs` has its row in docs/heuristics.md, with
//!   the same value, and the table names no constant the code lacks;
//! - the word for a past round of work (see `banned_words`) appears nowhere but in that history
//!   file: evidence is a bench command and seed, which anyone can run again.
//!
//! A synopsis is a fenced block whose info string is `synopsis`: each line starting with
//! `vq3d-colmap SUBCOMMAND` begins one, and the indented lines after it continue it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// Every file under `dir` (recursively), sorted.
fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

struct Fence {
    info: String,
    body: Vec<String>,
}

/// The fenced blocks of a Markdown text, and its text outside them (one string per line).
fn split_fences(text: &str) -> (Vec<Fence>, Vec<String>) {
    let mut fences = Vec::new();
    let mut prose = Vec::new();
    let mut cur: Option<Fence> = None;
    for line in text.lines() {
        if let Some(rest) = line.trim_start().strip_prefix("```") {
            match cur.take() {
                Some(f) => fences.push(f),
                None => cur = Some(Fence { info: rest.trim().to_string(), body: Vec::new() }),
            }
            prose.push(String::new());
        } else if let Some(f) = cur.as_mut() {
            f.body.push(line.to_string());
            prose.push(String::new());
        } else {
            prose.push(line.to_string());
        }
    }
    assert!(cur.is_none(), "unterminated code block");
    (fences, prose)
}

/// The `--long-option` names in a text.
fn long_options(text: &str) -> BTreeSet<String> {
    let b = text.as_bytes();
    let mut out = BTreeSet::new();
    let mut i = 0;
    while i + 2 < b.len() {
        let starts =
            b[i] == b'-' && b[i + 1] == b'-' && (i == 0 || !(b[i - 1] == b'-' || b[i - 1].is_ascii_alphanumeric()));
        if starts && b[i + 2].is_ascii_lowercase() {
            let mut j = i + 2;
            while j < b.len() && (b[j].is_ascii_lowercase() || b[j].is_ascii_digit() || b[j] == b'-') {
                j += 1;
            }
            out.insert(text[i..j].trim_end_matches('-').to_string());
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn help(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_vq3d-colmap")).args(args).arg("--help").output().unwrap();
    assert!(out.status.success(), "vq3d-colmap {args:?} --help failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// The options `--help` lists: a line indented by at most 6 columns that starts with `-`
/// (clap's layout; descriptions are indented further), its first `--name`.
fn help_options(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let indent = line.len() - line.trim_start().len();
        if indent == 0 || indent > 6 || !line.trim_start().starts_with('-') {
            continue;
        }
        if let Some(first) = long_options(line).into_iter().next() {
            out.insert(first);
        }
    }
    out.remove("--help");
    out.remove("--version");
    out
}

/// The subcommands `vq3d-colmap --help` lists under `Commands:` (without `help`).
fn subcommands() -> Vec<String> {
    let text = help(&[]);
    let mut out = Vec::new();
    let mut in_commands = false;
    for line in text.lines() {
        if line.trim_end() == "Commands:" {
            in_commands = true;
            continue;
        }
        if in_commands {
            if !line.starts_with("  ") {
                break;
            }
            let indent = line.len() - line.trim_start().len();
            if indent <= 4
                && let Some(name) = line.split_whitespace().next().filter(|n| *n != "help")
            {
                out.push(name.to_string());
            }
        }
    }
    assert!(!out.is_empty(), "no subcommands found in `vq3d-colmap --help`:\n{text}");
    out
}

/// Every synopsis in docs/: subcommand → (file, options named).
fn synopses() -> BTreeMap<String, Vec<(String, BTreeSet<String>)>> {
    let mut out: BTreeMap<String, Vec<(String, BTreeSet<String>)>> = BTreeMap::new();
    for path in files_under(&root().join("docs")) {
        if path.extension().is_none_or(|e| e != "md") {
            continue;
        }
        let rel = path.strip_prefix(root()).unwrap().display().to_string();
        let (fences, _) = split_fences(&std::fs::read_to_string(&path).unwrap());
        for f in fences.into_iter().filter(|f| f.info == "synopsis") {
            let mut cur: Option<(String, String)> = None;
            let mut finish = |c: Option<(String, String)>| {
                if let Some((sub, text)) = c {
                    out.entry(sub).or_default().push((rel.clone(), long_options(&text)));
                }
            };
            for line in &f.body {
                if let Some(rest) = line.strip_prefix("vq3d-colmap ") {
                    finish(cur.take());
                    let sub = rest.split_whitespace().next().unwrap_or("").to_string();
                    cur = Some((sub, rest.to_string()));
                } else if let Some(c) = cur.as_mut().filter(|_| line.starts_with(char::is_whitespace)) {
                    c.1.push('\n');
                    c.1.push_str(line);
                } else if !line.trim().is_empty() {
                    panic!("{rel}: synopsis line `{line}` neither starts a `vq3d-colmap` command nor continues one");
                }
            }
            finish(cur.take());
        }
    }
    out
}

#[test]
fn every_synopsis_matches_the_help_of_its_subcommand() {
    let synopses = synopses();
    let global = help_options(&help(&[]));
    let mut problems = Vec::new();
    for sub in subcommands() {
        let Some(entries) = synopses.get(&sub) else {
            problems.push(format!("`vq3d-colmap {sub}` has no synopsis block (```synopsis) in docs/"));
            continue;
        };
        let real = help_options(&help(&[&sub]));
        let mut named = BTreeSet::new();
        for (file, opts) in entries {
            for o in opts {
                if !real.contains(o) && !global.contains(o) {
                    problems.push(format!("{file}: `vq3d-colmap {sub}` has no option {o} (its --help lists {real:?})"));
                }
            }
            named.extend(opts.iter().cloned());
        }
        for o in real.difference(&named).filter(|o| !global.contains(*o)) {
            let files: Vec<&str> = entries.iter().map(|(f, _)| f.as_str()).collect();
            problems.push(format!("`vq3d-colmap {sub} --help` lists {o}, which the synopsis in {files:?} leaves out"));
        }
    }
    for sub in synopses.keys() {
        if Command::new(env!("CARGO_BIN_EXE_vq3d-colmap"))
            .args([sub.as_str(), "--help"])
            .output()
            .is_ok_and(|o| !o.status.success())
        {
            problems.push(format!("docs/ has a synopsis for `vq3d-colmap {sub}`, which is not a subcommand"));
        }
    }
    assert!(problems.is_empty(), "docs/ synopses out of step with --help:\n{}", problems.join("\n"));
}

/// Paragraphs of a Markdown text outside code blocks: runs of non-blank lines, a table row or
/// a list item starting a paragraph of its own; each with its first line number and its words.
fn paragraphs(text: &str) -> Vec<(usize, usize)> {
    let (_, prose) = split_fences(text);
    let mut out = Vec::new();
    let mut cur: Option<(usize, usize)> = None;
    for (i, line) in prose.iter().enumerate() {
        let t = line.trim_start();
        let item = t.starts_with("- ")
            || t.starts_with("* ")
            || t.starts_with('|')
            || t.starts_with('#')
            || t.split_once(". ").is_some_and(|(n, _)| !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()));
        if t.is_empty() || item {
            out.extend(cur.take());
        }
        if !t.is_empty() {
            let c = cur.get_or_insert((i + 1, 0));
            c.1 += t.split_whitespace().count();
        }
        if t.starts_with('|') || t.starts_with('#') {
            out.extend(cur.take());
        }
    }
    out.extend(cur);
    out
}

#[test]
fn readme_is_a_page_and_reconstruct_md_a_reference() {
    let readme = read("README.md");
    let lines = readme.lines().count();
    assert!(lines <= 350, "README.md has {lines} lines (at most 350: move detail into docs/)");
    let long: Vec<String> = paragraphs(&readme)
        .into_iter()
        .filter(|&(_, words)| words > 150)
        .map(|(line, words)| format!("line {line}: {words} words"))
        .collect();
    assert!(long.is_empty(), "README.md paragraphs over 150 words: {long:?}");
    let reconstruct = read("docs/reconstruct.md").lines().count();
    assert!(
        reconstruct <= 500,
        "docs/reconstruct.md has {reconstruct} lines (at most 500: dated runs go to docs/benchmarks/history.md)"
    );
    assert!(
        root().join("docs/benchmarks/history.md").is_file(),
        "the measurement log docs/benchmarks/history.md is missing"
    );
}

/// The banned word and its plural, spelled so that this file does not contain them.
fn banned_words() -> [String; 2] {
    let w = ["ses", "sion"].concat();
    [w.clone(), w + "s"]
}

#[test]
fn no_round_of_work_is_cited_outside_the_history() {
    let banned = banned_words();
    let history = root().join("docs/benchmarks/history.md");
    let mut files = vec![root().join("README.md")];
    for dir in ["docs", "src", "tests", "benches", "colmap-profiles"] {
        files.extend(files_under(&root().join(dir)));
    }
    let mut hits = Vec::new();
    for path in files.iter().filter(|p| **p != history) {
        let Ok(text) = std::fs::read_to_string(path) else { continue }; // binary fixtures
        for (n, line) in text.lines().enumerate() {
            // Whole words as `grep -w` sees them: letters, digits and `_` make a word.
            let found = line
                .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                .any(|w| banned.iter().any(|b| w.eq_ignore_ascii_case(b)));
            if found {
                hits.push(format!("{}:{}: {}", path.strip_prefix(root()).unwrap().display(), n + 1, line.trim()));
            }
        }
    }
    assert!(
        hits.is_empty(),
        "cite a bench command and seed (or the commit), not a round of work; dated runs belong in docs/benchmarks/history.md:\n{}",
        hits.join("\n")
    );
}

#[test]
fn paragraph_counting_sees_tables_lists_and_code_apart() {
    let text =
        "one two three\nfour\n\n| a | b |\n|---|---|\n- five six\n- seven\n```\nnot counted at all\n```\neight\n";
    assert_eq!(paragraphs(text), vec![(1, 4), (4, 5), (5, 1), (6, 3), (7, 2), (11, 1)]);
    assert_eq!(
        long_options("[--chunk-frames N [--no-final-ba]] --x ---y a--b"),
        ["--chunk-frames", "--no-final-ba", "--x"].map(String::from).into()
    );
}

/// `(name, value)` of every `pub const` in chunked mapping's heuristics, as written there.
fn heuristic_consts() -> Vec<(String, String)> {
    let src = read("src/pipeline/chunked/heuristics.rs");
    src.lines()
        .filter_map(|l| l.strip_prefix("pub const "))
        .filter_map(|rest| {
            let (name, rest) = rest.split_once(':')?;
            let value = rest.split_once('=')?.1.trim().trim_end_matches(';').trim();
            Some((name.trim().to_string(), value.replace('_', "")))
        })
        .collect()
}

#[test]
fn the_heuristics_table_lists_every_tuned_constant_with_its_value() {
    let consts = heuristic_consts();
    assert!(consts.len() >= 20, "heuristics.rs parsed to only {} constants", consts.len());
    let doc = read("docs/heuristics.md");
    let mut rows: BTreeMap<String, String> = BTreeMap::new();
    for line in doc.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() > 3 && cells[1].starts_with('`') {
            rows.insert(cells[1].trim_matches('`').to_string(), cells[2].replace(',', ""));
        }
    }
    for (name, value) in &consts {
        let Some(doc_value) = rows.get(name) else { panic!("docs/heuristics.md has no row for `{name}`") };
        let same = match (doc_value.parse::<f64>(), value.parse::<f64>()) {
            (Ok(a), Ok(b)) => a == b,
            _ => doc_value == value,
        };
        assert!(same, "`{name}` is {value} in heuristics.rs but {doc_value} in docs/heuristics.md");
    }
    for name in rows.keys() {
        assert!(consts.iter().any(|(n, _)| n == name), "docs/heuristics.md lists `{name}`, which heuristics.rs lacks");
    }
}
