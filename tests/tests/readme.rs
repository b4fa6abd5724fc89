//! The README is the user's door and `docs/` the rooms behind it. Over the README and every
//! `docs/*.md` page: the key-expression table matches `common/src/keys.rs`, every `wpg`
//! command line shown parses, every file named exists, every relative link (and `#anchor`)
//! resolves; and every docs page is linked from the README.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use wpg_common::keys::{self, ALL_TOPICS};
use wpg_tests::{Proc, bin, root};

/// A documentation page: its path relative to the repository root, and its text.
struct Page {
    path: PathBuf,
    text: String,
}

/// The README, then every `docs/*.md` page in name order.
fn pages() -> Vec<Page> {
    let root = root();
    let mut paths = vec![PathBuf::from("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .map(|p| p.strip_prefix(&root).unwrap().to_owned())
        .collect();
    docs.sort();
    assert!(!docs.is_empty(), "no pages in docs/");
    paths.extend(docs);
    paths
        .into_iter()
        .map(|path| {
            let text = std::fs::read_to_string(root.join(&path)).unwrap();
            Page { path, text }
        })
        .collect()
}

/// The lines of `text` outside fenced code blocks.
fn prose_lines(text: &str) -> impl Iterator<Item = &str> {
    let mut in_block = false;
    text.lines().filter(move |l| {
        if l.starts_with("```") {
            in_block = !in_block;
            return false;
        }
        !in_block
    })
}

/// The lines of `text` inside fenced code blocks.
fn code_lines(text: &str) -> Vec<&str> {
    let mut in_block = false;
    text.lines()
        .filter(|l| {
            if l.starts_with("```") {
                in_block = !in_block;
                return false;
            }
            in_block
        })
        .collect()
}

/// `line` without its inline code spans.
fn without_code_spans(line: &str) -> String {
    line.split('`').step_by(2).collect::<Vec<_>>().join("")
}

/// The targets of the Markdown links and images of `text` (`[..](target)`), outside code.
fn link_targets(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in prose_lines(text) {
        let line = without_code_spans(line);
        let mut rest = line.as_str();
        while let Some(i) = rest.find("](") {
            rest = &rest[i + 2..];
            let end = rest.find(')').expect("a link without its closing parenthesis");
            out.push(rest[..end].trim().to_owned());
            rest = &rest[end..];
        }
    }
    out
}

/// GitHub's anchor of a heading: lower case, letters, digits, `-` and `_` kept, spaces to `-`,
/// everything else dropped.
fn slug(heading: &str) -> String {
    heading
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The anchors of every heading of `text`; repeated headings get `-1`, `-2`, … as on GitHub.
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    for line in prose_lines(text) {
        let Some(h) = line.strip_prefix('#') else { continue };
        let title = h.trim_start_matches('#').trim();
        let base = slug(title);
        let mut a = base.clone();
        let mut n = 0;
        while seen.contains(&a) {
            n += 1;
            a = format!("{base}-{n}");
        }
        seen.insert(a);
    }
    seen
}

/// `p` with its `.` and `..` components resolved, without touching the file system.
fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                assert!(out.pop(), "{} leaves the repository", p.display());
            }
            c => out.push(c),
        }
    }
    out
}

#[test]
fn key_table_matches_the_keys_module() {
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
    let mut tables = 0;
    for page in pages() {
        let table: BTreeSet<(String, String)> = page
            .text
            .lines()
            .filter(|l| l.starts_with("| `wpg/"))
            .map(|l| {
                let cells: Vec<&str> = l.split('|').map(str::trim).collect();
                (cells[1].trim_matches('`').to_owned(), cells[2].trim_matches('`').to_owned())
            })
            .collect();
        if !table.is_empty() {
            assert_eq!(table, expected, "the key table of {}", page.path.display());
            tables += 1;
        }
    }
    assert_eq!(tables, 1, "one page holds the key table");
}

#[test]
fn every_wpg_command_line_parses() {
    let mut checked = 0;
    for page in pages() {
        for line in code_lines(&page.text) {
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
                let args: Vec<&str> = args
                    .into_iter()
                    .map(|a| if a == "DEG" || a == "M" { "1" } else { a })
                    .collect();
                args.iter().for_each(|a| assert!(!a.is_empty()));
                let mut with_help = args.clone();
                with_help.push("--help");
                let mut p = Proc::spawn(&bin("wpg"), &with_help);
                let status = p.wait(std::time::Duration::from_secs(30));
                assert!(
                    status.success(),
                    "`wpg {}` of {} does not parse:\n{}",
                    args.join(" "),
                    page.path.display(),
                    p.output()
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 20, "only {checked} command lines found");
}

#[test]
fn every_file_the_pages_name_exists() {
    let mut n = 0;
    for page in pages() {
        for word in page.text.split(|c: char| c.is_whitespace() || "`()[],".contains(c)) {
            let w = word.trim_end_matches(['.', ':']);
            let looks_like_path = [
                "config/",
                "deploy/",
                "models/",
                "clients/",
                "common/",
                "services/",
                "docs/",
                "tests/run",
            ]
            .iter()
            .any(|p| w.starts_with(p));
            if looks_like_path && !w.contains('*') && !w.contains('{') && !w.contains('<') {
                assert!(
                    root().join(w).exists(),
                    "{} names {w}, which does not exist",
                    page.path.display()
                );
                n += 1;
            }
        }
    }
    assert!(n > 50, "only {n} file names found");
}

#[test]
fn every_relative_link_resolves() {
    let root = root();
    let mut n = 0;
    for page in pages() {
        let dir = page.path.parent().unwrap();
        for target in link_targets(&page.text) {
            if target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            let (file, anchor) = match target.split_once('#') {
                Some((f, a)) => (f, Some(a)),
                None => (target.as_str(), None),
            };
            let file = if file.is_empty() { page.path.clone() } else { normalise(&dir.join(file)) };
            assert!(
                root.join(&file).exists(),
                "{} links to {target}, but {} does not exist",
                page.path.display(),
                file.display()
            );
            if let Some(anchor) = anchor {
                let text = std::fs::read_to_string(root.join(&file)).unwrap();
                assert!(
                    anchors(&text).contains(anchor),
                    "{} links to {target}, but {} has no heading #{anchor}",
                    page.path.display(),
                    file.display()
                );
            }
            n += 1;
        }
    }
    assert!(n > 20, "only {n} links found");
}

#[test]
fn every_docs_page_is_linked_from_the_readme() {
    let pages = pages();
    let linked: BTreeSet<PathBuf> = link_targets(&pages[0].text)
        .iter()
        .map(|t| normalise(Path::new(t.split('#').next().unwrap())))
        .collect();
    for page in &pages[1..] {
        assert!(linked.contains(&page.path), "README.md does not link {}", page.path.display());
    }
}

#[test]
fn the_readme_stays_a_door() {
    let pages = pages();
    let lines = pages[0].text.lines().count();
    assert!(lines <= 200, "README.md has {lines} lines: move the details to docs/");
    // .ci/run runs the test command the README shows.
    assert!(code_lines(&pages[0].text).contains(&"tests/run"));
}

#[test]
fn slugs_are_githubs() {
    assert_eq!(
        slug("Feasibility: is the reference walkable?"),
        "feasibility-is-the-reference-walkable"
    );
    assert_eq!(slug("The simulated robot: `wpg up --sim`"), "the-simulated-robot-wpg-up---sim");
    assert_eq!(slug("2. Data flow and ticks"), "2-data-flow-and-ticks");
    let a = anchors("# A\n## B\n```\n# not a heading\n```\n## B\n");
    assert_eq!(a, ["a", "b", "b-1"].iter().map(|s| s.to_string()).collect());
}
