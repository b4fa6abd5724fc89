//! The design the code cites lives in the repository: every citation of a section of
//! `docs/design.md` in a source, config or documentation file names a section `## N. …` that
//! the document has, and no citation of a design document outside the repository is left.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use wpg_tests::root;

/// How the code cites the design: `(docs/design.md §3)`.
const CITATION: &str = concat!("design.md", " §");

/// The old form, which named a document that is not in the repository.
const BARE: &str = concat!("DESIGN", " §");

/// The repository's own text files: sources, configuration, scripts and documentation,
/// without build outputs, environments and hidden directories.
fn text_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            // Hidden directories are the version control's and tools' (.git, .venv), but for
            // the CI script and the cargo configuration.
            let skipped = (name.starts_with('.') && name != ".ci" && name != ".config")
                || ["target", "out", "build", "__pycache__", "node_modules"]
                    .contains(&name.as_str())
                || name.ends_with(".egg-info");
            if !skipped {
                text_files(&path, out);
            }
        } else {
            let ext = path.extension().map(|e| e.to_string_lossy().into_owned());
            let text = matches!(
                ext.as_deref(),
                Some("rs" | "py" | "toml" | "md" | "sh" | "json5" | "yml" | "yaml" | "txt")
            ) || name == "run";
            if text {
                out.push(path);
            }
        }
    }
}

/// The section numbers `N` of the headings `## N. Title` of `text`.
fn sections(text: &str) -> BTreeSet<u32> {
    text.lines()
        .filter_map(|l| l.strip_prefix("## "))
        .filter_map(|h| h.split_once(". "))
        .filter_map(|(n, _)| n.parse().ok())
        .collect()
}

/// The section numbers cited after each `marker` in `text`, with their line numbers.
fn cited(text: &str, marker: &str) -> Vec<(usize, Option<u32>)> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        for (at, _) in line.match_indices(marker) {
            let digits: String =
                line[at + marker.len()..].chars().take_while(char::is_ascii_digit).collect();
            out.push((i + 1, digits.parse().ok()));
        }
    }
    out
}

#[test]
fn every_design_citation_resolves() {
    let root = root();
    let design = std::fs::read_to_string(root.join("docs/design.md")).unwrap();
    let sections = sections(&design);
    assert!(sections.len() >= 10, "docs/design.md has sections {sections:?}");
    let mut files = Vec::new();
    text_files(&root, &mut files);
    let mut citations = 0;
    for file in &files {
        let Ok(text) = std::fs::read_to_string(file) else { continue };
        let shown = file.strip_prefix(&root).unwrap().display();
        for (line, section) in cited(&text, CITATION) {
            let section = section.unwrap_or_else(|| panic!("{shown}:{line}: a § without a number"));
            assert!(
                sections.contains(&section),
                "{shown}:{line} cites section {section} of docs/design.md, which has no `## {section}.`"
            );
            citations += 1;
        }
        let bare = cited(&text, BARE);
        assert!(
            bare.is_empty(),
            "{shown}:{} cites `{BARE}…`, a document outside the repository: cite docs/design.md",
            bare[0].0
        );
    }
    // The code cites the design in a dozen places; finding none means the search is broken.
    assert!(citations >= 12, "only {citations} citations of docs/design.md found");
}

#[test]
fn the_design_cites_its_own_sections() {
    let design = std::fs::read_to_string(root().join("docs/design.md")).unwrap();
    let sections = sections(&design);
    for (line, section) in cited(&design, "(§") {
        let section = section.expect("a number after §");
        assert!(sections.contains(&section), "docs/design.md:{line} cites §{section}");
    }
    // Numbered in order, from 1.
    assert_eq!(
        sections.iter().copied().collect::<Vec<_>>(),
        (1..=sections.len() as u32).collect::<Vec<_>>()
    );
}
