//! The documents stand alone: no tracked file points outside the repository (a clone has
//! nothing beside it), and every Markdown link and every `.md` file named exists.

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The tracked files (`git ls-files`), else, outside a git checkout, every file below the root
/// but build outputs and hidden folders other than .ci.
fn tracked_files() -> Vec<PathBuf> {
    let git = std::process::Command::new("git")
        .args(["ls-files", "-z"])
        .current_dir(root())
        .output()
        .ok();
    if let Some(o) = git.filter(|o| o.status.success() && !o.stdout.is_empty()) {
        return (o.stdout.split(|b| *b == 0))
            .filter(|p| !p.is_empty())
            .map(|p| PathBuf::from(String::from_utf8_lossy(p).into_owned()))
            .collect();
    }
    let mut files = Vec::new();
    let mut dirs = vec![PathBuf::new()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(root().join(&dir)).unwrap() {
            let entry = entry.unwrap();
            let name = entry.file_name().to_string_lossy().into_owned();
            let path = dir.join(&name);
            let skipped = name == "target" || (name.starts_with('.') && name != ".ci");
            match entry.file_type().unwrap().is_dir() {
                true if !skipped => dirs.push(path),
                true => {}
                false => files.push(path),
            }
        }
    }
    files
}

/// The tracked text files with their content (binary fixtures and corpora left out).
fn text_files() -> Vec<(PathBuf, String)> {
    tracked_files()
        .into_iter()
        .filter_map(|p| {
            let bytes = std::fs::read(root().join(&p)).ok()?;
            String::from_utf8(bytes).ok().map(|text| (p, text))
        })
        .collect()
}

/// `path` (relative to the root) with `.` and `..` resolved; None when it leaves the root.
fn inside(path: &Path) -> Option<PathBuf> {
    let mut parts: Vec<&std::ffi::OsStr> = Vec::new();
    for c in path.components() {
        match c {
            Component::Normal(p) => parts.push(p),
            Component::CurDir => {}
            Component::ParentDir => {
                parts.pop()?;
            }
            Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(parts.iter().collect())
}

/// The path-like words of a text (letters, digits and `_-./~`) that contain `needle`.
fn words_with<'a>(text: &'a str, needle: &'a str) -> impl Iterator<Item = &'a str> + 'a {
    let path_char = |c: char| c.is_ascii_alphanumeric() || "_-./~".contains(c);
    text.split(move |c: char| !path_char(c))
        .filter(move |w| w.contains(needle))
}

/// A Markdown text without its fenced code blocks: commands and configuration for the reader
/// to run where they are (`posefm = { path = "../posefm" }` in another crate), not links.
fn prose(text: &str) -> String {
    let mut fenced = false;
    let lines = text.lines().filter(|l| {
        fenced ^= l.starts_with("```");
        !fenced && !l.starts_with("```")
    });
    lines.map(|l| format!("{l}\n")).collect()
}

/// No tracked file names a path above the repository or an absolute path into the machine's
/// shared folder; every `../` path stays inside.
#[test]
fn no_tracked_file_points_outside_the_repository() {
    let up = concat!("..", "/");
    let shared = concat!("/work/", "shared");
    let mut outside = Vec::new();
    for (file, text) in text_files() {
        let dir = file.parent().unwrap_or(Path::new(""));
        let text = match file.extension().is_some_and(|e| e == "md") {
            true => prose(&text),
            false => text,
        };
        for word in words_with(&text, up) {
            let start = word.find(up).unwrap();
            let relative = word[start..].trim_end_matches('.');
            if inside(&dir.join(relative)).is_none() {
                outside.push(format!("{}: {word}", file.display()));
            }
        }
        if text.contains(shared) {
            outside.push(format!("{}: {shared}", file.display()));
        }
    }
    assert!(outside.is_empty(), "paths outside the repository: {outside:#?}");
}

/// Every relative link of a Markdown file reaches a file or folder of the repository, and
/// every `.md` file any tracked file names is one of the repository's.
#[test]
fn every_document_link_and_name_exists() {
    let files = tracked_files();
    let names: BTreeSet<String> = (files.iter())
        .filter_map(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .collect();
    let mut missing = Vec::new();
    for (file, text) in text_files() {
        let dir = file.parent().unwrap_or(Path::new(""));
        if file.extension().is_some_and(|e| e == "md") {
            for link in text.split("](").skip(1) {
                let target = link.split(')').next().unwrap_or("");
                let target = target.split('#').next().unwrap_or("");
                if target.is_empty() || target.contains("://") || target.starts_with("mailto:") {
                    continue;
                }
                let exists = inside(&dir.join(target)).is_some_and(|p| root().join(p).exists());
                if !exists {
                    missing.push(format!("{}: link ({target})", file.display()));
                }
            }
        }
        for word in words_with(&text, ".md") {
            let word = word.trim_end_matches('.');
            let Some(name) = word.rsplit('/').next().filter(|n| n.ends_with(".md")) else {
                continue;
            };
            if name.len() > ".md".len() && !names.contains(name) {
                missing.push(format!("{}: {word}", file.display()));
            }
        }
    }
    assert!(missing.is_empty(), "not in the repository: {missing:#?}");
}
