//! The documents the code cites live in the repository: every citation of a section of
//! `docs/design.md` (the design) or of `docs/reference-code.md` (what the authors' code does) in
//! a source, config or documentation file names a section `## N. …` that the document has, and
//! no citation of a document outside the repository is left.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use wpg_tests::root;

/// A document of `docs/` that the code cites by section.
struct Cited {
    /// Its path from the repository root.
    path: &'static str,
    /// How the code cites it: `(docs/design.md §3)`.
    citation: &'static str,
    /// The old form, which named a document that is not in the repository.
    bare: &'static str,
    /// Fewer citations than this means the search is broken.
    min_citations: usize,
    /// Fewer sections than this means the headings are not found.
    min_sections: usize,
}

/// The design, cited in a dozen places.
const DESIGN: Cited = Cited {
    path: "docs/design.md",
    citation: concat!("design.md", " §"),
    bare: concat!("DESIGN", " §"),
    min_citations: 12,
    min_sections: 10,
};

/// What the authors' reference code does, cited where the code relies on it.
const REFERENCE_CODE: Cited = Cited {
    path: "docs/reference-code.md",
    citation: concat!("reference-code.md", " §"),
    bare: concat!("REFERENCE", "-CODE"),
    min_citations: 10,
    min_sections: 10,
};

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

/// Every citation of `doc` in the repository's text files names one of its sections, there are
/// at least `doc.min_citations` of them, and no file cites the old form `doc.bare`.
fn check_citations(doc: &Cited) {
    let root = root();
    let text = std::fs::read_to_string(root.join(doc.path)).unwrap();
    let sections = sections(&text);
    assert!(sections.len() >= doc.min_sections, "{} has sections {sections:?}", doc.path);
    let mut files = Vec::new();
    text_files(&root, &mut files);
    let mut citations = 0;
    for file in &files {
        let Ok(text) = std::fs::read_to_string(file) else { continue };
        let shown = file.strip_prefix(&root).unwrap().display();
        for (line, section) in cited(&text, doc.citation) {
            let section = section.unwrap_or_else(|| panic!("{shown}:{line}: a § without a number"));
            assert!(
                sections.contains(&section),
                "{shown}:{line} cites section {section} of {}, which has no `## {section}.`",
                doc.path
            );
            citations += 1;
        }
        let bare = cited(&text, doc.bare);
        assert!(
            bare.is_empty(),
            "{shown}:{} cites `{}…`, a document outside the repository: cite {}",
            bare[0].0,
            doc.bare,
            doc.path
        );
    }
    assert!(citations >= doc.min_citations, "only {citations} citations of {} found", doc.path);
}

/// `doc`'s references to its own sections, `(§N)`, resolve, and its sections are numbered in
/// order from 1.
fn check_own_sections(doc: &Cited) {
    let text = std::fs::read_to_string(root().join(doc.path)).unwrap();
    let sections = sections(&text);
    for (line, section) in cited(&text, "(§") {
        let section = section.expect("a number after §");
        assert!(sections.contains(&section), "{}:{line} cites §{section}", doc.path);
    }
    assert_eq!(
        sections.iter().copied().collect::<Vec<_>>(),
        (1..=sections.len() as u32).collect::<Vec<_>>(),
        "the sections of {}",
        doc.path
    );
}

#[test]
fn every_design_citation_resolves() {
    check_citations(&DESIGN);
}

#[test]
fn every_reference_code_citation_resolves() {
    check_citations(&REFERENCE_CODE);
}

#[test]
fn the_design_cites_its_own_sections() {
    check_own_sections(&DESIGN);
}

#[test]
fn the_reference_code_page_cites_its_own_sections() {
    check_own_sections(&REFERENCE_CODE);
}
