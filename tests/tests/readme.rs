//! The README is the user's door: its key-expression table matches `common/src/keys.rs`, every
//! `wpg` command line it shows parses, and every file it names exists.

use std::collections::BTreeSet;

use wpg_common::keys::{self, ALL_TOPICS};
use wpg_tests::{Proc, bin, root};

fn readme() -> String {
    std::fs::read_to_string(root().join("README.md")).unwrap()
}

#[test]
fn key_table_matches_the_keys_module() {
    let table: BTreeSet<(String, String)> = readme()
        .lines()
        .filter(|l| l.starts_with("| `wpg/"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells[1].trim_matches('`').to_owned(), cells[2].trim_matches('`').to_owned())
        })
        .collect();
    let mut expected: BTreeSet<(String, String)> =
        ALL_TOPICS.iter().map(|t| (t.key("{robot}"), t.message.to_owned())).collect();
    expected.insert((
        keys::status("{robot}", keys::Service::Clock).replace("clock", "{service}"),
        "ServiceStatus".into(),
    ));
    expected.insert((
        keys::alive("{robot}", keys::Service::Clock).replace("clock", "{service}"),
        "liveliness token".into(),
    ));
    expected.insert((keys::lease("{robot}", "{session id}"), "liveliness token".into()));
    assert_eq!(table, expected);
}

#[test]
fn every_wpg_command_line_parses() {
    let text = readme();
    let mut in_block = false;
    let mut checked = 0;
    for line in text.lines() {
        if line.starts_with("```") {
            in_block = !in_block;
            continue;
        }
        if !in_block {
            continue;
        }
        // The part after `&&`, without a trailing comment.
        let cmd = line.split("&&").last().unwrap().split('#').next().unwrap().trim();
        let Some(rest) =
            cmd.strip_prefix("target/release/wpg ").or_else(|| cmd.strip_prefix("wpg "))
        else {
            continue;
        };
        // Alternatives written `a | b` are checked one by one.
        let words: Vec<&str> = rest.split_whitespace().collect();
        let (sub, flags) = words.split_first().unwrap();
        for alternative in flags.split(|w| *w == "|") {
            let mut args: Vec<&str> = vec![sub];
            args.extend(alternative.iter().map(|w| w.trim_matches('\'')));
            let args: Vec<&str> =
                args.into_iter().map(|a| if a == "DEG" || a == "M" { "1" } else { a }).collect();
            args.iter().for_each(|a| assert!(!a.is_empty()));
            let mut with_help = args.clone();
            with_help.push("--help");
            let mut p = Proc::spawn(&bin("wpg"), &with_help);
            let status = p.wait(std::time::Duration::from_secs(30));
            assert!(status.success(), "`wpg {}` does not parse:\n{}", args.join(" "), p.output());
            checked += 1;
        }
    }
    assert!(checked >= 8, "only {checked} command lines found");
}

#[test]
fn every_file_the_readme_names_exists() {
    let text = readme();
    let mut n = 0;
    for word in text.split(|c: char| c.is_whitespace() || "`()[],".contains(c)) {
        let w = word.trim_end_matches(['.', ':']);
        let looks_like_path =
            ["config/", "deploy/", "models/", "clients/", "common/", "services/", "tests/run"]
                .iter()
                .any(|p| w.starts_with(p));
        if looks_like_path && !w.contains('*') && !w.contains('{') && !w.contains('<') {
            assert!(root().join(w).exists(), "README names {w}, which does not exist");
            n += 1;
        }
    }
    assert!(n > 10);
}
