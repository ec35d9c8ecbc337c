//! Docs that cannot go stale (issue 29, item 3): every relative link and anchor in README.md,
//! BENCHMARKS.md and docs/ resolves; every `fleet ...` command in a shell block parses with the
//! real command line; docs/cli.md is what `fleet cli-reference` prints.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use clap::Parser;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// README.md, BENCHMARKS.md and every Markdown file under docs/.
fn documents() -> Vec<PathBuf> {
    let mut files = vec![root().join("README.md"), root().join("BENCHMARKS.md")];
    let mut dirs = vec![root().join("docs")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "md") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

/// A line of a document, with what kind of block it is in.
struct Line<'a> {
    number: usize,
    text: &'a str,
    /// The fence's language when inside a fenced block (`""` for a bare fence).
    fence: Option<&'a str>,
}

fn lines(text: &str) -> Vec<Line<'_>> {
    let mut out = Vec::new();
    let mut fence: Option<(&str, &str)> = None;
    for (i, l) in text.lines().enumerate() {
        let t = l.trim_start();
        let marker = if t.starts_with("```") {
            Some("```")
        } else if t.starts_with("~~~") {
            Some("~~~")
        } else {
            None
        };
        match (marker, fence) {
            (Some(m), None) => {
                fence = Some((m, t.trim_start_matches(m).trim()));
                continue;
            }
            (Some(m), Some((open, _))) if m == open && t.trim_start_matches(m).trim().is_empty() => {
                fence = None;
                continue;
            }
            _ => {}
        }
        out.push(Line { number: i + 1, text: l, fence: fence.map(|(_, lang)| lang) });
    }
    out
}

/// GitHub's anchor of a heading: lower case, letters, digits, `-` and `_` kept, spaces to `-`,
/// everything else dropped; a repeated heading gets `-1`, `-2`, ...
fn anchors(text: &str) -> Vec<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = Vec::new();
    for l in lines(text).into_iter().filter(|l| l.fence.is_none()) {
        let Some(h) = l.text.strip_prefix('#') else { continue };
        let h = h.trim_start_matches('#');
        if !h.starts_with(' ') {
            continue;
        }
        let mut slug = String::new();
        for c in h.trim().chars() {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                slug.extend(c.to_lowercase());
            } else if c == ' ' {
                slug.push('-');
            }
        }
        let n = seen.entry(slug.clone()).or_insert(0);
        out.push(if *n == 0 { slug.clone() } else { format!("{slug}-{n}") });
        *n += 1;
    }
    out
}

/// The targets of the inline links and images of a line, outside inline code.
fn link_targets(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_code = false;
    let b: Vec<char> = line.chars().collect();
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            '`' => in_code = !in_code,
            ']' if !in_code && b.get(i + 1) == Some(&'(') => {
                let mut depth = 0;
                let mut j = i + 2;
                let mut t = String::new();
                while j < b.len() && !(b[j] == ')' && depth == 0) {
                    if b[j] == '(' {
                        depth += 1;
                    }
                    if b[j] == ')' {
                        depth -= 1;
                    }
                    t.push(b[j]);
                    j += 1;
                }
                // `[text](target "title")`
                out.push(t.split_whitespace().next().unwrap_or_default().to_string());
                i = j;
            }
            _ => {}
        }
        i += 1;
    }
    out
}

#[test]
fn every_relative_link_and_anchor_resolves() {
    let mut broken = Vec::new();
    let mut anchors_of: BTreeMap<PathBuf, Vec<String>> = BTreeMap::new();
    let mut checked = 0;
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).unwrap();
        for l in lines(&text).into_iter().filter(|l| l.fence.is_none()) {
            for t in link_targets(l.text) {
                if t.contains("://") || t.starts_with("mailto:") || t.is_empty() {
                    continue;
                }
                checked += 1;
                let (path, anchor) = t.split_once('#').map_or((t.as_str(), None), |(p, a)| (p, Some(a)));
                let target = if path.is_empty() { doc.clone() } else { doc.parent().unwrap().join(path) };
                let shown = format!("{}:{}: {t}", doc.strip_prefix(root()).unwrap().display(), l.number);
                if !target.exists() {
                    broken.push(format!("{shown}: no such file"));
                    continue;
                }
                if let Some(a) = anchor {
                    let list = anchors_of
                        .entry(target.canonicalize().unwrap())
                        .or_insert_with(|| anchors(&std::fs::read_to_string(&target).unwrap_or_default()));
                    if !list.iter().any(|x| x == a) {
                        broken.push(format!("{shown}: no heading with that anchor"));
                    }
                }
            }
        }
    }
    assert!(checked > 50, "only {checked} relative links found: is the parser blind?");
    assert!(broken.is_empty(), "{} broken links:\n{}", broken.len(), broken.join("\n"));
}

/// The repository paths a line names in backticks: a top-level directory of the repository
/// followed by a path that ends in a file's extension or in `/` (`core/src/protocol/plant/`,
/// `launcher/src/up/routers.rs`). Zenoh keys (`sim/state`, `chaos/0`) have neither.
fn source_paths(line: &str) -> Vec<String> {
    const TOP: [&str; 14] = [
        "core/",
        "sim/",
        "simulator/",
        "agent/",
        "chaos/",
        "bus/",
        "launcher/",
        "tests/",
        "tender-service/",
        "tools/",
        "scenarios/",
        "docs/",
        ".ci/",
        "target/",
    ];
    const EXT: [&str; 9] = [".rs", ".toml", ".md", ".py", ".js", ".html", ".sh", ".json", ".png"];
    line.split('`')
        .skip(1)
        .step_by(2)
        .filter(|s| TOP.iter().any(|t| s.starts_with(t)) && !s.starts_with("target/"))
        .filter(|s| !s.contains(char::is_whitespace) && !s.contains(['*', '{', '<', '$']))
        .filter(|s| s.ends_with('/') || EXT.iter().any(|e| s.ends_with(e)))
        .map(str::to_string)
        .collect()
}

#[test]
fn every_source_path_a_document_names_exists() {
    let mut missing = Vec::new();
    let mut checked = 0;
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).unwrap();
        // BENCHMARKS.md's history names the files as they were then.
        let text = text.split("\n# History").next().unwrap_or(&text);
        for l in lines(text).into_iter().filter(|l| l.fence.is_none()) {
            for p in source_paths(l.text) {
                checked += 1;
                if !root().join(&p).exists() {
                    missing.push(format!("{}:{}: {p}", doc.strip_prefix(root()).unwrap().display(), l.number));
                }
            }
        }
    }
    assert!(checked > 40, "only {checked} source paths found: is the parser blind?");
    assert!(missing.is_empty(), "{} paths that do not exist (moved?):\n{}", missing.len(), missing.join("\n"));
}

#[test]
fn source_paths_are_found_and_zenoh_keys_are_not() {
    let l = "see `core/src/protocol/plant/` and `launcher/src/up/routers.rs`, not `sim/state` or `chaos/0`";
    assert_eq!(source_paths(l), ["core/src/protocol/plant/", "launcher/src/up/routers.rs"]);
}

/// Splits a shell line into words: quotes, `$(...)` and escapes kept together; `None` past a
/// `#` comment. The operators `&&`, `||`, `;` and `|` end a command.
fn shell_commands(line: &str) -> Vec<Vec<String>> {
    let mut cmds = vec![Vec::new()];
    let mut word = String::new();
    let mut has_word = false;
    let c: Vec<char> = line.chars().collect();
    let mut i = 0;
    let end_word = |word: &mut String, has: &mut bool, cmds: &mut Vec<Vec<String>>| {
        if *has {
            cmds.last_mut().unwrap().push(std::mem::take(word));
            *has = false;
        }
    };
    while i < c.len() {
        match c[i] {
            '\'' => {
                has_word = true;
                i += 1;
                while i < c.len() && c[i] != '\'' {
                    word.push(c[i]);
                    i += 1;
                }
            }
            '"' => {
                has_word = true;
                i += 1;
                while i < c.len() && c[i] != '"' {
                    if c[i] == '\\' && i + 1 < c.len() {
                        i += 1;
                    }
                    word.push(c[i]);
                    i += 1;
                }
            }
            '\\' if i + 1 < c.len() => {
                has_word = true;
                word.push(c[i + 1]);
                i += 1;
            }
            '$' if c.get(i + 1) == Some(&'(') => {
                // A command substitution: one word, whatever it prints.
                has_word = true;
                let mut depth = 0;
                while i < c.len() {
                    word.push(c[i]);
                    if c[i] == '(' {
                        depth += 1;
                    } else if c[i] == ')' {
                        depth -= 1;
                        if depth == 0 {
                            break;
                        }
                    }
                    i += 1;
                }
            }
            '#' if !has_word => break,
            ' ' | '\t' => end_word(&mut word, &mut has_word, &mut cmds),
            '&' | '|' | ';' => {
                end_word(&mut word, &mut has_word, &mut cmds);
                while i + 1 < c.len() && matches!(c[i + 1], '&' | '|') {
                    i += 1;
                }
                cmds.push(Vec::new());
            }
            '>' | '<' => {
                // A redirection and its file are not the command's.
                end_word(&mut word, &mut has_word, &mut cmds);
                while i + 1 < c.len() && matches!(c[i + 1], '>' | '&' | '(') {
                    i += 1;
                }
                while i + 1 < c.len() && c[i + 1] == ' ' {
                    i += 1;
                }
                while i + 1 < c.len() && !matches!(c[i + 1], ' ' | '&' | '|' | ';') {
                    i += 1;
                }
            }
            ch => {
                has_word = true;
                word.push(ch);
            }
        }
        i += 1;
    }
    end_word(&mut word, &mut has_word, &mut cmds);
    cmds.retain(|c| !c.is_empty());
    cmds
}

/// The `fleet` invocations of a document's shell blocks (continuation lines joined, `$ `
/// prompts and `VAR=value` prefixes dropped), with their line numbers.
fn fleet_commands(text: &str) -> Vec<(usize, Vec<String>)> {
    let mut out = Vec::new();
    let mut pending: Option<(usize, String)> = None;
    for l in lines(text) {
        let Some(lang) = l.fence else { continue };
        if !matches!(lang, "sh" | "bash" | "shell" | "console") {
            continue;
        }
        let t = l.text.trim();
        let (start, mut joined) = pending.take().unwrap_or((l.number, String::new()));
        let t = t.strip_prefix("$ ").unwrap_or(t);
        joined.push_str(t.strip_suffix('\\').unwrap_or(t));
        joined.push(' ');
        if t.ends_with('\\') {
            pending = Some((start, joined));
            continue;
        }
        for mut words in shell_commands(&joined) {
            while words.first().is_some_and(|w| w.contains('=') && !w.starts_with('-')) {
                words.remove(0);
            }
            for w in ["sudo", "exec", "time", "nohup"] {
                if words.first().is_some_and(|x| x == w) {
                    words.remove(0);
                }
            }
            if words.first().is_some_and(|w| w == "fleet" || w.ends_with("/fleet")) {
                out.push((start, words));
            }
        }
    }
    out
}

#[test]
fn the_shell_parser_finds_commands_as_a_reader_would() {
    let t = "```sh\n$ FLEET_X=1 ./target/release/fleet up --horizon 2 \\\n  --mode realtime  # a comment\n\
             fleet get 'fleet/**' --json | jq . && fleet keys > out.txt\n```\nfleet not-in-a-block\n";
    let c = fleet_commands(t);
    let words: Vec<Vec<&str>> = c.iter().map(|(_, w)| w.iter().map(String::as_str).collect()).collect();
    assert_eq!(
        words,
        vec![
            vec!["./target/release/fleet", "up", "--horizon", "2", "--mode", "realtime"],
            vec!["fleet", "get", "fleet/**", "--json"],
            vec!["fleet", "keys"],
        ]
    );
    assert_eq!(c[0].0, 2);
    assert_eq!(shell_commands("fleet a \"$(cat x)\" b")[0], ["fleet", "a", "$(cat x)", "b"]);
}

#[test]
fn every_fleet_command_in_a_shell_block_parses() {
    let mut bad = Vec::new();
    let mut checked = 0;
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).unwrap();
        for (n, words) in fleet_commands(&text) {
            checked += 1;
            let mut argv = words.clone();
            argv[0] = "fleet".into();
            if let Err(e) = launcher::Cli::try_parse_from(&argv) {
                use clap::error::ErrorKind;
                if !matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
                    let first = e.to_string().lines().next().unwrap_or_default().to_string();
                    bad.push(format!(
                        "{}:{n}: {}\n    {first}",
                        doc.strip_prefix(root()).unwrap().display(),
                        words.join(" ")
                    ));
                }
            }
        }
    }
    assert!(checked > 30, "only {checked} fleet commands found in shell blocks");
    assert!(bad.is_empty(), "{} commands the CLI refuses:\n{}", bad.len(), bad.join("\n"));
}

#[test]
fn the_cli_reference_is_what_the_binary_prints() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fleet")).arg("cli-reference").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let printed = String::from_utf8(o.stdout).unwrap();
    let file = std::fs::read_to_string(root().join("docs/cli.md")).unwrap_or_default();
    assert!(
        printed == file,
        "docs/cli.md is not what `fleet cli-reference` prints: regenerate it with \
         `./target/debug/fleet cli-reference > docs/cli.md`"
    );
}
