//! The layer rule of ARCHITECTURE.md, enforced on the imports of src/ (the library; the binary
//! and python/ are apps above it and import through `posefm::`).
//!
//! Every module of the library is in one layer, by its top-level module. An import (a
//! `crate::`, `super::` or `self::` path, or a path through a child module, in code or in a
//! `use`) may point to its own layer or below, never up. Within a layer no circle: between
//! the sibling modules of each parent (the top-level modules of a layer, the files of a
//! folder) the imports form no cycle. A module and its own descendants are one unit: a parent
//! uses its children, and children share their parent's items. Re-exports are followed to the
//! module that defines the item, so `crate::Motion` counts as an import of geometry. Test
//! code (`#[cfg(test)]` items) is not part of the library as built and may check a module
//! with anything in the crate.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The layers from the ground up, by top-level module; the crate root (lib.rs) re-exports the
/// API and sits above them all.
const LAYERS: &[(&str, &[&str])] = &[
    ("ground", &["error", "geometry", "arch"]),
    ("platform", &["gpu", "io", "weights", "synth"]),
    ("kernels", &["ops"]),
    ("model", &["model"]),
    ("engine", &["engine"]),
    ("analysis", &["uncertainty", "eval", "plot"]),
    ("workflows", &["run", "bench", "kernel_catalog", "ros2"]),
];

/// A module path without `crate::`, segments joined by `::`; "" is the crate root.
type Module = String;

fn layer_of(module: &str) -> Option<usize> {
    if module.is_empty() {
        return Some(LAYERS.len());
    }
    let top = module.split("::").next().unwrap_or_default();
    LAYERS.iter().position(|(_, tops)| tops.contains(&top))
}

fn layer_name(layer: usize) -> &'static str {
    LAYERS.get(layer).map_or("crate root", |l| l.0)
}

fn parent(module: &str) -> Option<Module> {
    (!module.is_empty()).then(|| module.rsplit_once("::").map_or("", |p| p.0).to_string())
}

fn join(base: &str, name: &str) -> Module {
    match base {
        "" => name.to_string(),
        _ => format!("{base}::{name}"),
    }
}

/// The module of a source file under src/: lib.rs is the root, a/mod.rs and a.rs are `a`.
fn module_of(relative: &Path) -> Module {
    let mut parts: Vec<String> = relative
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let file = parts.pop().unwrap_or_default();
    let stem = file.trim_end_matches(".rs");
    if !matches!(stem, "lib" | "mod") {
        parts.push(stem.to_string());
    }
    parts.join("::")
}

/// The tokens of Rust source that paths are made of: identifiers (with `$crate`), `::`, `{`,
/// `}`, `,`, `;`, `*`; comments, strings and character literals are dropped, every other
/// character is a separator (`#`).
fn tokens(src: &str) -> Vec<String> {
    let c: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    while i < c.len() {
        match c[i] {
            '/' if peek(&c, i + 1) == '/' => {
                while i < c.len() && c[i] != '\n' {
                    i += 1;
                }
            }
            '/' if peek(&c, i + 1) == '*' => {
                let mut depth = 0;
                while i < c.len() {
                    if c[i] == '/' && peek(&c, i + 1) == '*' {
                        depth += 1;
                        i += 2;
                    } else if c[i] == '*' && peek(&c, i + 1) == '/' {
                        depth -= 1;
                        i += 2;
                        if depth == 0 {
                            break;
                        }
                    } else {
                        i += 1;
                    }
                }
            }
            'r' | 'b' if raw_string_hashes(&c[i..]).is_some() => {
                let (skip, hashes) = raw_string_hashes(&c[i..]).unwrap_or_default();
                i += skip;
                let end: Vec<char> = std::iter::once('"')
                    .chain("#".repeat(hashes).chars())
                    .collect();
                while i < c.len() && !c[i..].starts_with(&end) {
                    i += 1;
                }
                i += end.len();
            }
            '"' => {
                i += 1;
                while i < c.len() && c[i] != '"' {
                    i += if c[i] == '\\' { 2 } else { 1 };
                }
                i += 1;
            }
            '\'' if peek(&c, i + 1) == '\\' || peek(&c, i + 2) == '\'' => {
                // A character literal ('a', '\'', '\u{..}'); a lifetime has no closing quote.
                i += if peek(&c, i + 1) == '\\' { 3 } else { 2 };
                while i < c.len() && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
            }
            ':' if peek(&c, i + 1) == ':' => {
                out.push("::".to_string());
                i += 2;
            }
            '$' if ch_is_ident_start(peek(&c, i + 1)) => {
                let start = i;
                i += 1;
                while i < c.len() && ident(c[i]) {
                    i += 1;
                }
                out.push(c[start..i].iter().collect());
            }
            ch if ch_is_ident_start(ch) => {
                let start = i;
                while i < c.len() && ident(c[i]) {
                    i += 1;
                }
                out.push(c[start..i].iter().collect());
            }
            ch if ch.is_ascii_digit() => {
                while i < c.len() && (ident(c[i]) || c[i] == '.') {
                    i += 1;
                }
                out.push("#".into());
            }
            ch @ ('{' | '}' | ',' | ';' | '*') => {
                out.push(ch.to_string());
                i += 1;
            }
            ch if ch.is_whitespace() => i += 1,
            _ => {
                out.push("#".into());
                i += 1;
            }
        }
    }
    out
}

fn peek(c: &[char], i: usize) -> char {
    c.get(i).copied().unwrap_or('\0')
}

fn ch_is_ident_start(ch: char) -> bool {
    ch.is_alphabetic() || ch == '_'
}

/// For a raw string or byte string starting at `c` (r"..", r#".."#, br"..", b".."): the
/// characters before its text and the number of #.
fn raw_string_hashes(c: &[char]) -> Option<(usize, usize)> {
    let mut i = 0;
    if c.first() == Some(&'b') {
        i = 1;
        if c.get(1) == Some(&'"') {
            return Some((2, 0));
        }
    }
    if c.get(i) != Some(&'r') {
        return None;
    }
    i += 1;
    let hashes = c[i..].iter().take_while(|&&h| h == '#').count();
    (c.get(i + hashes) == Some(&'"')).then_some((i + hashes + 1, hashes))
}

/// One source file: its module and its tokens.
struct File {
    module: Module,
    tokens: Vec<String>,
}

/// The paths of a file, each as (module the code is in, segments): inline modules (`mod
/// tests { .. }`) are followed so that `super::` inside them resolves; groups `a::{b, c::d}`
/// are expanded.
fn paths(file: &File) -> Vec<(Module, Vec<String>)> {
    let t = &file.tokens;
    let mut out = Vec::new();
    // Inline modules open at these brace depths.
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0;
    let mut i = 0;
    let here = |inline: &[(String, usize)]| {
        inline
            .iter()
            .fold(file.module.clone(), |m, (name, _)| join(&m, name))
    };
    while i < t.len() {
        if is_test_attribute(t, i) {
            i = item_end(t, i + 4);
            continue;
        }
        match t[i].as_str() {
            "{" => depth += 1,
            "}" => {
                depth -= 1;
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
            }
            "mod" if t.get(i + 2).is_some_and(|b| b == "{") => {
                inline.push((t[i + 1].clone(), depth));
                depth += 1;
                i += 3;
                continue;
            }
            word if is_ident(word) && (i == 0 || t[i - 1] != "::") => {
                let module = here(&inline);
                let (end, found) = path_tree(t, i, Vec::new());
                out.extend(found.into_iter().map(|(p, _)| (module.clone(), p)));
                i = end;
                continue;
            }
            _ => {}
        }
        i += 1;
    }
    out
}

/// Whether `#[cfg(test)]` starts at token `i` (its tokens: cfg, `(`, test, `)`, brackets
/// dropped).
fn is_test_attribute(t: &[String], i: usize) -> bool {
    t[i] == "cfg"
        && t.get(i + 2).is_some_and(|x| x == "test")
        && t.get(i + 3).is_some_and(|x| x == "#")
}

/// The index after the item starting at token `i`: its `;`, or the brace closing its body.
fn item_end(t: &[String], mut i: usize) -> usize {
    while i < t.len() && t[i] != ";" && t[i] != "{" {
        i += 1;
    }
    if t.get(i).is_some_and(|x| x == "{") {
        let mut depth = 0;
        while i < t.len() {
            match t[i].as_str() {
                "{" => depth += 1,
                "}" => {
                    depth -= 1;
                    if depth == 0 {
                        break;
                    }
                }
                _ => {}
            }
            i += 1;
        }
    }
    i + 1
}

fn is_ident(s: &str) -> bool {
    s.chars()
        .next()
        .is_some_and(|c| ch_is_ident_start(c) || c == '$')
}

/// A path and the name it brings into scope (its last segment, or the name after `as`).
type Named = (Vec<String>, String);

/// The path starting at token `i` (after `prefix`), with its groups expanded: (the index
/// after it, the paths of two segments or more, a glob `a::*` ending in "*").
fn path_tree(t: &[String], mut i: usize, prefix: Vec<String>) -> (usize, Vec<Named>) {
    let mut path = prefix;
    let mut out = Vec::new();
    loop {
        match t.get(i).map(String::as_str) {
            Some(w) if is_ident(w) => {
                path.push(w.to_string());
                i += 1;
            }
            Some("*") => {
                path.push("*".into());
                i += 1;
                break;
            }
            Some("{") => {
                i += 1;
                while t.get(i).is_some_and(|x| x != "}") {
                    let (end, found) = path_tree(t, i, path.clone());
                    out.extend(found);
                    // Past the comma (or a token that ends no path), not the closing brace.
                    i = if t.get(end).is_some_and(|x| x == "}") {
                        end
                    } else {
                        end + 1
                    };
                }
                return (i + 1, out);
            }
            _ => break,
        }
        if t.get(i).is_some_and(|x| x == "::") {
            i += 1;
        } else {
            break;
        }
    }
    let mut name = path.last().cloned().unwrap_or_default();
    if t.get(i).is_some_and(|x| x == "as") {
        name = t.get(i + 1).cloned().unwrap_or_default();
        i += 2;
    }
    if path.len() >= 2 {
        out.push((path, name));
    }
    (i, out)
}

/// The modules and re-exports of the library, and the resolution of paths to modules.
struct Crate {
    modules: BTreeSet<Module>,
    /// (module, name) -> the module path the name re-exports (`pub use a::b::Name`).
    reexports: BTreeMap<(Module, String), (Module, Vec<String>)>,
}

impl Crate {
    fn new(files: &[File]) -> Crate {
        let mut modules: BTreeSet<Module> = files.iter().map(|f| f.module.clone()).collect();
        let mut reexports = BTreeMap::new();
        for f in files {
            let t = &f.tokens;
            for (i, w) in t.iter().enumerate() {
                if w == "mod" && t.get(i + 2).is_some_and(|b| b == "{") {
                    modules.insert(join(&f.module, &t[i + 1]));
                }
                // `pub use` and `pub(crate) use` at any depth: each leaf name to its path.
                let is_pub_use = w == "use"
                    && (t.get(i.wrapping_sub(1)).is_some_and(|p| p == "pub")
                        || (i >= 4 && t[i - 4] == "pub"));
                if is_pub_use {
                    let (_, found) = path_tree(t, i + 1, Vec::new());
                    for (p, name) in found {
                        reexports.insert((f.module.clone(), name), (f.module.clone(), p));
                    }
                }
            }
        }
        Crate { modules, reexports }
    }

    /// The module a path in `at` refers to, None when it leaves the crate (std, other crates).
    fn resolve(&self, at: &str, path: &[String]) -> Option<Module> {
        self.resolve_depth(at, path, 0)
    }

    fn resolve_depth(&self, at: &str, path: &[String], depth: usize) -> Option<Module> {
        if depth > 16 {
            return None;
        }
        let (mut module, rest) = match path[0].as_str() {
            "crate" | "$crate" => (String::new(), &path[1..]),
            "self" => (at.to_string(), &path[1..]),
            "super" => {
                let mut m = at.to_string();
                let mut k = 0;
                while path.get(k).is_some_and(|s| s == "super") {
                    m = parent(&m)?;
                    k += 1;
                }
                (m, &path[k..])
            }
            // A child module of this one (or a name it re-exports).
            first if self.modules.contains(&join(at, first)) => (at.to_string(), path),
            _ => return None,
        };
        let mut k = 0;
        while k < rest.len() {
            let child = join(&module, &rest[k]);
            if self.modules.contains(&child) {
                module = child;
                k += 1;
                continue;
            }
            // A re-exported name: follow it to its definition.
            if let Some((from, target)) = self.reexports.get(&(module.clone(), rest[k].clone())) {
                let mut full = target.clone();
                full.extend_from_slice(&rest[k + 1..]);
                if full != path {
                    return self.resolve_depth(from, &full, depth + 1);
                }
            }
            break;
        }
        Some(module)
    }
}

/// Every import between modules: (from, to), both resolved, self-imports left out.
fn imports(files: &[File]) -> BTreeSet<(Module, Module)> {
    let krate = Crate::new(files);
    let mut edges = BTreeSet::new();
    for f in files {
        for (at, path) in paths(f) {
            if let Some(to) = krate.resolve(&at, &path) {
                if to != at {
                    edges.insert((at, to));
                }
            }
        }
    }
    edges
}

/// The children of their closest common ancestor that hold `a` and `b`; None when one holds
/// the other (a parent and its own descendants are one unit).
fn siblings(a: &str, b: &str) -> Option<(Module, Module)> {
    let (sa, sb): (Vec<&str>, Vec<&str>) = (a.split("::").collect(), b.split("::").collect());
    let common = sa.iter().zip(&sb).take_while(|(x, y)| x == y).count();
    if a.is_empty() || b.is_empty() || common == sa.len() || common == sb.len() {
        return None;
    }
    Some((sa[..=common].join("::"), sb[..=common].join("::")))
}

/// The violations of the rule: imports that point up, and circles between siblings.
fn check(files: &[File]) -> Vec<String> {
    let edges = imports(files);
    let mut errors = Vec::new();
    for (from, to) in &edges {
        // Within a module's own tree the layer is the same; only the crate root is above.
        let (Some(lf), Some(lt)) = (layer_of(from), layer_of(to)) else {
            errors.push(format!("{from} -> {to}: a module in no layer of LAYERS"));
            continue;
        };
        if lt > lf {
            errors.push(format!(
                "{from} ({}) imports {to} ({}): an import points up",
                layer_name(lf),
                layer_name(lt)
            ));
        }
    }
    // Circles among the children of each parent.
    let mut graph: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for (from, to) in &edges {
        if let Some((a, b)) = siblings(from, to) {
            graph.entry(a).or_default().insert(b);
        }
    }
    for cycle in cycles(&graph) {
        errors.push(format!("a circle: {}", cycle.join(" -> ")));
    }
    errors
}

/// Per group of modules that reach each other (more than one): the group, and the
/// shortest cycle through its first module.
fn cycles(graph: &BTreeMap<Module, BTreeSet<Module>>) -> Vec<Vec<Module>> {
    // Breadth first from `start`: every module reached, with the one it was reached from.
    let search = |start: &Module| {
        let mut from: BTreeMap<Module, Module> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([start.clone()]);
        while let Some(m) = queue.pop_front() {
            for n in graph.get(&m).into_iter().flatten() {
                if !from.contains_key(n) {
                    from.insert(n.clone(), m.clone());
                    queue.push_back(n.clone());
                }
            }
        }
        from
    };
    let mut grouped: BTreeSet<Module> = BTreeSet::new();
    let mut out = Vec::new();
    for start in graph.keys() {
        let from = search(start);
        if grouped.contains(start) || !from.contains_key(start) {
            continue;
        }
        let group = from.keys().filter(|m| search(m).contains_key(start));
        grouped.extend(group.cloned());
        let mut cycle = vec![start.clone()];
        let mut at = from[start].clone();
        while &at != start {
            cycle.push(at.clone());
            at = from[&at].clone();
        }
        cycle.push(start.clone());
        let n = cycle.len();
        cycle[1..n - 1].reverse();
        out.push(cycle);
    }
    out
}

/// The library's source files (src/ without src/bin/).
fn library() -> Vec<File> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    let mut dirs = vec![src.clone()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                if path != src.join("bin") {
                    dirs.push(path);
                }
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&path).unwrap();
                files.push(File {
                    module: module_of(path.strip_prefix(&src).unwrap()),
                    tokens: tokens(&text),
                });
            }
        }
    }
    files.sort_by(|a, b| a.module.cmp(&b.module));
    files
}

#[test]
fn imports_point_down_and_close_no_circle() {
    let files = library();
    assert!(files.len() > 40, "{} files: src/ not found?", files.len());
    let errors = check(&files);
    assert!(
        errors.is_empty(),
        "the layer rule is broken:\n{}",
        errors.join("\n")
    );
}

#[test]
fn every_top_level_module_has_a_layer() {
    let tops: BTreeSet<String> = library()
        .iter()
        .filter_map(|f| f.module.split("::").next().map(str::to_string))
        .filter(|m| !m.is_empty())
        .collect();
    for top in &tops {
        assert!(layer_of(top).is_some(), "{top} is in no layer of LAYERS");
    }
    for (_, modules) in LAYERS {
        for m in *modules {
            assert!(
                tops.contains(*m),
                "LAYERS names {m}, which src/ does not have"
            );
        }
    }
}

/// The checker itself: the library with one deliberate upward import.
#[test]
fn the_checker_finds_an_upward_import() {
    let mut files = library();
    let geometry = files
        .iter_mut()
        .find(|f| f.module == "geometry")
        .expect("src/geometry");
    // Ground importing the workflow layer, in a group, beside a comment and a string that
    // only look like imports.
    let snippet = "// use crate::bench;\nconst S: &str = \"crate::engine\";\nuse crate::{error::Result, run::Results as R};\n";
    geometry.tokens.extend(tokens(snippet));
    let errors = check(&files);
    let up: Vec<&String> = errors.iter().filter(|e| e.contains("points up")).collect();
    assert_eq!(
        up,
        ["geometry (ground) imports run::results (workflows): an import points up"]
    );
    // Since run imports geometry, the same import also closes a circle.
    assert!(
        errors
            .iter()
            .filter(|e| !e.contains("points up"))
            .all(|e| e.starts_with("a circle: ") && e.contains("geometry") && e.contains("run")),
        "{errors:?}"
    );
}

/// How paths resolve (re-exports, `super::` in an inline module, children, groups, character
/// literals), that test code is left out, and a circle between siblings.
#[test]
fn the_checker_resolves_paths_and_finds_circles() {
    let file = |module: &str, src: &str| File {
        module: module.into(),
        tokens: tokens(src),
    };
    let files = [
        file("", "pub mod io; pub mod geometry; pub use geometry::Pose;"),
        file("geometry", "pub struct Pose; fn f() -> crate::io::a::X { todo!() }"),
        file("io", "pub mod a; pub mod b; pub use a::X as Y;"),
        file(
            "io::a",
            "use super::b::Z; pub struct X; mod inline { use super::*; }\n#[cfg(test)]\nmod tests { use crate::Pose; }",
        ),
        file(
            "io::b",
            "pub struct Z; fn g(_: &crate::io::Y, _: crate::Pose) { let _ = ('{', '\\''); }",
        ),
    ];
    let edges = imports(&files);
    let want: BTreeSet<(Module, Module)> = [
        ("", "geometry"),
        ("geometry", "io::a"),
        ("io", "io::a"),
        ("io::a", "io::b"),
        ("io::a::inline", "io::a"),
        ("io::b", "geometry"),
        ("io::b", "io::a"),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    assert_eq!(edges, want);
    assert_eq!(
        check(&files),
        [
            "geometry (ground) imports io::a (platform): an import points up",
            "a circle: geometry -> io -> geometry",
            "a circle: io::a -> io::b -> io::a",
        ]
    );
}
