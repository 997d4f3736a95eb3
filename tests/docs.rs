//! The documents stand alone and say what the code does: no tracked file points outside the
//! repository (a clone has nothing beside it), every Markdown link and every `.md` file named
//! exists, the README is a short front door linking every topic page under docs/, the examples
//! there use the weights file the README's commands write, its Rust example is the crate page's,
//! which `cargo test --doc` compiles, and docs/performance.md's memory figures of
//! `--half-weights` are what `posefm bench` reports.

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};

use posefm::gpu::{self, Context, KernelSet};
use posefm::ModelKind;
use posefm::{synth, Engine, SamplerConfig};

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
    assert!(
        outside.is_empty(),
        "paths outside the repository: {outside:#?}"
    );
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

fn readme() -> String {
    std::fs::read_to_string(root().join("README.md")).unwrap()
}

/// The fenced code blocks of a Markdown text whose info string is `lang` ("" for none).
fn code_blocks(text: &str, lang: &str) -> Vec<String> {
    let mut blocks = Vec::new();
    let mut current: Option<(bool, String)> = None;
    for line in text.lines() {
        match (&mut current, line.strip_prefix("```")) {
            (None, Some(info)) => current = Some((info.trim() == lang, String::new())),
            (Some(_), Some(_)) => {
                let (wanted, block) = current.take().unwrap();
                if wanted {
                    blocks.push(block);
                }
            }
            (Some((_, block)), None) => {
                block.push_str(line);
                block.push('\n');
            }
            (None, None) => {}
        }
    }
    blocks
}

/// The topic pages the README links to (docs/*.md), with their text.
fn topic_pages() -> Vec<(PathBuf, String)> {
    let mut pages: Vec<(PathBuf, String)> = std::fs::read_dir(root().join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            (p, text)
        })
        .collect();
    pages.sort();
    pages
}

/// The README is a front door: at most 200 lines, and it links every topic page under docs/.
#[test]
fn readme_is_short_and_links_every_topic_page() {
    let text = readme();
    let lines = text.lines().count();
    assert!(
        lines <= 200,
        "README.md has {lines} lines: move the detail to docs/"
    );
    for (page, _) in topic_pages() {
        let name = page.file_name().unwrap().to_string_lossy();
        assert!(
            text.contains(&format!("](docs/{name})")),
            "README.md does not link docs/{name}"
        );
    }
}

/// A newcomer copies the README's commands in order, then a topic page's: every weights file
/// they use (`--weights`, `-w`, `Engine(...)`, `Weights::load`) is one that the README's
/// commands write (`synth-weights --out`, the converter's output) or the page's own.
#[test]
fn readme_examples_use_weights_its_commands_write() {
    let readme = readme();
    for (page, text) in topic_pages() {
        check_weights_written(&format!("{readme}\n{text}"), &page.display().to_string());
    }
    check_weights_written(&readme, "README.md");
}

fn check_weights_written(text: &str, name: &str) {
    let blocks: Vec<String> = ["", "rust", "python", "bash"]
        .iter()
        .flat_map(|lang| code_blocks(text, lang))
        .collect();
    let (mut written, mut used) = (BTreeSet::new(), BTreeSet::new());
    for block in &blocks {
        for line in block.lines() {
            let line = line.split(" # ").next().unwrap_or(line);
            let words: Vec<&str> = line.split_whitespace().collect();
            for (i, w) in words.iter().enumerate() {
                let next = words.get(i + 1).map(|n| n.trim_matches('"'));
                match (*w, next) {
                    ("--out" | "-o", Some(n)) if line.contains("synth-weights") => {
                        written.insert(n.to_string());
                    }
                    ("--weights" | "-w", Some(n)) if n.ends_with(".safetensors") => {
                        used.insert(n.to_string());
                    }
                    _ => {}
                }
            }
            if line.contains("convert.py") {
                written.extend(
                    (words.iter())
                        .filter(|w| w.ends_with(".safetensors"))
                        .map(|w| w.to_string()),
                );
            }
            for call in ["Engine(\"", "Weights::load(\""] {
                if let Some(rest) = line.split(call).nth(1) {
                    used.insert(rest.split('"').next().unwrap().to_string());
                }
            }
        }
    }
    assert!(!used.is_empty(), "no weights in the README's examples");
    let unwritten: Vec<&String> = used.difference(&written).collect();
    assert!(
        unwritten.is_empty(),
        "{name}: used but written by no README command: {unwritten:?} (written: {written:?})"
    );
}

/// The README's library example is the crate page's example with its hidden lines shown, so
/// it is the code `cargo test --doc` compiles, `main` and all.
#[test]
fn readme_library_example_is_the_compiled_one() {
    let lib = std::fs::read_to_string(root().join("src/lib.rs")).unwrap();
    let docs: String = (lib.lines())
        .map_while(|l| l.strip_prefix("//!"))
        .map(|l| format!("{}\n", l.strip_prefix(' ').unwrap_or(l)))
        .collect();
    let compiled: String = (code_blocks(&docs, "no_run")
        .first()
        .expect("the crate example"))
    .lines()
    .map(|l| format!("{}\n", l.strip_prefix("# ").unwrap_or(l)))
    .collect();
    let shown = code_blocks(&readme(), "rust");
    assert_eq!(shown.len(), 1, "one Rust example in the README");
    // The same code; the README may indent and break its lines otherwise.
    let tokens = |code: &str| code.split_whitespace().collect::<Vec<_>>().join(" ");
    assert_eq!(
        tokens(&shown[0]),
        tokens(&compiled),
        "README:\n{}",
        shown[0]
    );
    assert!(compiled.contains("fn main() -> posefm::Result<()>"));
}

/// "`--half-weights` ... as f16: H MB of GPU buffers instead of F" is what `posefm bench`
/// reports as GPU memory (its engine on the synthetic weights, measured once built) with and
/// without the flag, for lavapipe's cpu kernel set, where the figures were taken.
#[test]
fn readme_half_weights_memory_is_what_bench_reports() {
    let text = std::fs::read_to_string(root().join("docs/performance.md"))
        .unwrap()
        .replace('\n', " ");
    let (_, after) = text
        .split_once("as f16: ")
        .expect("the --half-weights figures");
    let (half, rest) =
        (after.split_once(" MB of GPU buffers instead of ")).expect("the --half-weights figures");
    let full = rest.split(|c: char| !c.is_ascii_digit()).next().unwrap();
    let (half, full): (u64, u64) = (half.parse().unwrap(), full.parse().unwrap());
    let weights = synth::synth_weights(ModelKind::PoseFm, 7);
    let megabytes = |half_weights: bool| {
        let options = gpu::Options {
            adapter: std::env::var("POSEFM_ADAPTER").ok(),
            half_weights,
            ..gpu::Options::default()
        };
        let ctx = Context::with_options(&options).expect("a GPU adapter (CI installs lavapipe)");
        let set = ctx.kernels.set;
        let engine = Engine::new(ctx, &weights, SamplerConfig::default()).unwrap();
        let mb = engine.ctx.gpu.allocated_bytes() as f64 / (1u64 << 20) as f64;
        (set, mb.round() as u64)
    };
    let (set, got_full) = megabytes(false);
    if set != KernelSet::Cpu {
        println!(
            "the {} kernel set: the README's figures are the cpu set's",
            set.name()
        );
        return;
    }
    assert_eq!((megabytes(true).1, got_full), (half, full));
}
