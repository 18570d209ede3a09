#![cfg(not(target_arch = "wasm32"))]
//! The import rule of `ARCHITECTURE.md`: which top-level module of `src/` may import which, and no
//! import circle between files. Reads every `.rs` file under `src/`, takes the paths that start
//! with `crate::`, `super::` or `self::` (in `use` declarations and inline, outside comments and
//! string literals), and checks them against [`ALLOWED`]. A failure names the file, the line and
//! the rule it breaks.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Which top-level modules each module may import (besides itself). `error` and `files` are
/// the foundation every module may use; the stages follow the data flow; `app` is the
/// application layer over the stages; `cli` and `server` are the two front ends over `app`,
/// which never import each other (the CLI's `serve` command starts the server: `cli` may name
/// `server`, never the reverse). This table is the one `ARCHITECTURE.md` states.
const ALLOWED: &[(&str, &[&str])] = &[
    ("error", &["fem", "rom"]),
    ("files", &[]),
    ("mesh", &[]),
    ("imaging", &["mesh"]),
    ("fem", &["mesh"]),
    ("model", &["mesh", "imaging", "fem"]),
    ("register", &["mesh", "imaging", "model", "fem"]),
    ("scenario", &["mesh", "imaging", "model", "fem"]),
    ("rom", &["mesh", "fem", "register", "scenario"]),
    ("web", &["mesh", "rom"]),
    (
        "app",
        &[
            "mesh", "imaging", "model", "register", "fem", "scenario", "rom",
        ],
    ),
    (
        "server",
        &[
            "app", "mesh", "imaging", "model", "register", "fem", "scenario", "rom",
        ],
    ),
    (
        "cli",
        &[
            "app", "server", "mesh", "imaging", "model", "register", "fem", "scenario", "rom",
        ],
    ),
    ("root", &[]),
];

/// Modules every module may import: the error type and the atomic file writer.
const FOUNDATION: &[&str] = &["error", "files"];

/// Imports the table does not allow, kept for now, each with its reason.
const EXCEPTIONS: &[(&str, &str, &str)] = &[];

/// File circles kept, each as its files, with the reason.
const KEPT_CIRCLES: &[(&[&str], &str)] = &[
    (
        &["src/register/align.rs", "src/register/orientation.rs"],
        "the orientation search scores candidates with align's ICP, and align's start calls the \
         search; `register` is being reworked by the fit's owner",
    ),
    (
        &[
            "src/register/bone/mod.rs",
            "src/register/fit/checks.rs",
            "src/register/fit/mod.rs",
            "src/register/image_fit.rs",
            "src/register/qa.rs",
        ],
        "qa.rs is the fit's report, a statistics helper and a VTU writer at once: the report \
         names the fit's stages and the stages call its statistics; splitting qa.rs (report to \
         fit/, statistics to their own module) breaks it; `register` is being reworked by the \
         fit's owner",
    ),
    (
        &["src/server/jobs.rs", "src/server/kinds.rs"],
        "the job runner dispatches to the kinds, which report to its `JobContext` (a type of \
         the runner's status); a context file of its own with the status types would break it",
    ),
];

/// A path of `crate::...` as found in a file.
#[derive(Debug)]
struct Import {
    line: usize,
    /// A `pub use`: a re-export, which names an item without using it (not an edge of the
    /// circle check).
    reexport: bool,
    /// The path from the crate root, e.g. `["fem", "material", "MaterialModel"]`.
    path: Vec<String>,
}

fn source_files(dir: &Path, files: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            source_files(&path, files);
        } else if path.extension().is_some_and(|e| e == "rs") {
            files.push(path);
        }
    }
}

/// The source with comments and the contents of string and character literals blanked (line
/// breaks kept, so that line numbers stay).
fn code_only(text: &str) -> String {
    let chars: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    let blank = |c: char| if c == '\n' { '\n' } else { ' ' };
    while i < chars.len() {
        let c = chars[i];
        let next = chars.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < chars.len() && chars[i] != '\n' {
                out.push(' ');
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < chars.len() {
                if chars[i] == '/' && chars.get(i + 1) == Some(&'*') {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if chars[i] == '*' && chars.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    out.push(blank(chars[i]));
                    i += 1;
                }
            }
        } else if c == 'r' && (next == Some('"') || next == Some('#')) && !ident_before(&chars, i) {
            let mut hashes = 0;
            let mut j = i + 1;
            while chars.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if chars.get(j) != Some(&'"') {
                out.push(c);
                i += 1;
                continue;
            }
            out.extend(std::iter::repeat_n(' ', j + 1 - i));
            i = j + 1;
            while i < chars.len() {
                if chars[i] == '"' && (0..hashes).all(|h| chars.get(i + 1 + h) == Some(&'#')) {
                    out.extend(std::iter::repeat_n(' ', 1 + hashes));
                    i += 1 + hashes;
                    break;
                }
                out.push(blank(chars[i]));
                i += 1;
            }
        } else if c == '"' {
            out.push(' ');
            i += 1;
            while i < chars.len() && chars[i] != '"' {
                if chars[i] == '\\' {
                    out.push(' ');
                    i += 1;
                }
                if i < chars.len() {
                    out.push(blank(chars[i]));
                    i += 1;
                }
            }
            out.push(' ');
            i += 1;
        } else if c == '\'' && is_char_literal(&chars, i) {
            let end = (i + 1..chars.len()).find(|&j| chars[j] == '\'' && chars[j - 1] != '\\');
            let end = end.unwrap_or(i);
            out.extend(std::iter::repeat_n(' ', end + 1 - i));
            i = end + 1;
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn ident_before(chars: &[char], i: usize) -> bool {
    i > 0 && (chars[i - 1].is_alphanumeric() || chars[i - 1] == '_')
}

/// A `'` opening a character literal (`'a'`, `'\n'`), not a lifetime (`'a`).
fn is_char_literal(chars: &[char], i: usize) -> bool {
    matches!(
        (chars.get(i + 1), chars.get(i + 2)),
        (Some('\\'), _) | (Some(_), Some('\''))
    )
}

/// The module path of a file (`src/fem/material.rs` -> `["fem", "material"]`, `src/fem/mod.rs`
/// -> `["fem"]`, `src/lib.rs` -> `[]`).
fn module_of(relative: &Path) -> Vec<String> {
    let mut parts: Vec<String> = relative
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if !matches!(stem, "mod" | "lib" | "main") {
        parts.push(stem.to_string());
    }
    parts
}

/// Expands a `use` tree (`crate::{a::b, c::{d, e}}`) into its paths.
fn expand_tree(tree: &str) -> Vec<String> {
    let tree: String = tree.chars().filter(|c| !c.is_whitespace()).collect();
    let Some(open) = tree.find('{') else {
        return vec![tree];
    };
    let prefix = &tree[..open];
    let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
    let mut parts = Vec::new();
    let (mut depth, mut start) = (0, 0);
    for (i, c) in inner.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(&inner[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&inner[start..]);
    parts
        .into_iter()
        .filter(|p| !p.is_empty())
        .flat_map(expand_tree)
        .map(|p| {
            if p == "self" {
                prefix.trim_end_matches("::").to_string()
            } else {
                format!("{prefix}{p}")
            }
        })
        .collect()
}

/// Resolves `super::`/`self::`/`crate::` against the file's module; `None` for other paths
/// (external crates, local names).
fn absolute(path: &str, module: &[String]) -> Option<Vec<String>> {
    let path = path.split(" as ").next().unwrap_or(path);
    let mut segments = path.split("::").map(str::to_string);
    let first = segments.next()?;
    let mut base: Vec<String> = match first.as_str() {
        "crate" => Vec::new(),
        "self" => module.to_vec(),
        "super" => module[..module.len().checked_sub(1)?].to_vec(),
        _ => return None,
    };
    for s in segments {
        if s == "super" {
            base.pop()?;
        } else if !s.is_empty() && s != "*" {
            base.push(s);
        }
    }
    Some(base)
}

/// The inline modules of a file (`mod tests { ... }`): name and byte range.
fn inline_modules(code: &str) -> Vec<(String, std::ops::Range<usize>)> {
    let bytes = code.as_bytes();
    let mut found = Vec::new();
    let mut i = 0;
    while let Some(at) = code[i..].find("mod ") {
        let start = i + at;
        i = start + 4;
        if start > 0 && (bytes[start - 1].is_ascii_alphanumeric() || bytes[start - 1] == b'_') {
            continue;
        }
        let rest = &code[start + 4..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let after = rest[name.len()..].trim_start();
        if name.is_empty() || !after.starts_with('{') {
            continue;
        }
        let open = start + 4 + rest.len() - after.len();
        let mut depth = 0;
        let end = (open..code.len())
            .find(|&j| {
                match bytes[j] {
                    b'{' => depth += 1,
                    b'}' => depth -= 1,
                    _ => {}
                }
                depth == 0
            })
            .unwrap_or(code.len());
        found.push((name, open..end));
    }
    found
}

/// The imports of one file: its `use` declarations and the inline `crate::`/`super::` paths.
fn imports_of(code: &str, file_module: &[String]) -> Vec<Import> {
    let line_of = |offset: usize| code[..offset].matches('\n').count() + 1;
    let inline = inline_modules(code);
    // The module at a byte offset: the file's and the inline modules around it.
    let module_at = |offset: usize| {
        let mut module = file_module.to_vec();
        module.extend(
            inline
                .iter()
                .filter(|(_, range)| range.contains(&offset))
                .map(|(name, _)| name.clone()),
        );
        module
    };
    let mut found = Vec::new();
    let mut in_use = vec![false; code.len()];
    let bytes = code.as_bytes();
    let mut i = 0;
    while let Some(at) = code[i..].find("use ") {
        let start = i + at;
        i = start + 4;
        let word_start =
            start == 0 || !(bytes[start - 1].is_ascii_alphanumeric() || bytes[start - 1] == b'_');
        if !word_start {
            continue;
        }
        let Some(end) = code[start..].find(';').map(|e| start + e) else {
            break;
        };
        for flag in &mut in_use[start..end] {
            *flag = true;
        }
        let reexport = code[..start].trim_end().ends_with("pub")
            || code[..start].trim_end().ends_with(')') && code[..start].contains("pub(");
        for path in expand_tree(&code[start + 4..end]) {
            if let Some(path) = absolute(&path, &module_at(start)) {
                found.push(Import {
                    line: line_of(start),
                    reexport,
                    path,
                });
            }
        }
    }
    for key in ["crate::", "super::"] {
        let mut i = 0;
        while let Some(at) = code[i..].find(key) {
            let start = i + at;
            i = start + key.len();
            let ident = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
            if in_use[start] || (start > 0 && (ident(bytes[start - 1]) || bytes[start - 1] == b':'))
            {
                continue;
            }
            let end = (start..code.len())
                .find(|&j| !(ident(bytes[j]) || bytes[j] == b':'))
                .unwrap_or(code.len());
            let text = code[start..end].trim_end_matches(':');
            if let Some(path) = absolute(text, &module_at(start)) {
                found.push(Import {
                    line: line_of(start),
                    reexport: false,
                    path,
                });
            }
        }
    }
    found.sort_by_key(|i| i.line);
    found
}

/// The file a path names: its longest prefix that is a module file.
fn file_of(path: &[String], files: &BTreeMap<Vec<String>, PathBuf>) -> Option<PathBuf> {
    if path.len() == 1 && matches!(path[0].as_str(), "Error" | "Result") {
        return files.get(&vec!["error".to_string()]).cloned();
    }
    (1..=path.len())
        .rev()
        .find_map(|n| files.get(&path[..n].to_vec()).cloned())
}

struct Source {
    relative: PathBuf,
    module: Vec<String>,
    imports: Vec<Import>,
}

fn read_sources() -> Vec<Source> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    source_files(&root, &mut files);
    files
        .iter()
        .filter(|f| !f.ends_with("main.rs"))
        .map(|file| {
            let relative = file.strip_prefix(&root).expect("under src").to_path_buf();
            let module = module_of(&relative);
            let text = std::fs::read_to_string(file).expect("a readable source file");
            let imports = imports_of(&code_only(&text), &module);
            Source {
                relative: Path::new("src").join(relative),
                module,
                imports,
            }
        })
        .collect()
}

fn top(module: &[String]) -> &str {
    module.first().map_or("root", |m| m.as_str())
}

/// The imports of `sources` against [`ALLOWED`], one message each.
fn violations(sources: &[Source]) -> Vec<String> {
    let rules: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    let mut broken = Vec::new();
    for source in sources {
        let from = top(&source.module);
        let Some(allowed) = rules.get(from) else {
            broken.push(format!(
                "{}: module `{from}` is not in the table ALLOWED of tests/architecture.rs: add it (and to ARCHITECTURE.md)",
                source.relative.display()
            ));
            continue;
        };
        for import in &source.imports {
            let to = import
                .path
                .first()
                .map(|s| match s.as_str() {
                    "Error" | "Result" => "error",
                    other => other,
                })
                .unwrap_or("root");
            let excepted = EXCEPTIONS
                .iter()
                .any(|(file, module, _)| source.relative == Path::new(file) && *module == to);
            if to == from || FOUNDATION.contains(&to) || allowed.contains(&to) || excepted {
                continue;
            }
            broken.push(format!(
                "{}:{}: `{from}` imports `crate::{}`, but `{from}` may import only {:?} (and {FOUNDATION:?}); see the import rule in ARCHITECTURE.md",
                source.relative.display(),
                import.line,
                import.path.join("::"),
                allowed
            ));
        }
    }
    broken
}

#[test]
fn every_import_follows_the_table() {
    let broken = violations(&read_sources());
    assert!(
        broken.is_empty(),
        "imports against the rule:\n{}",
        broken.join("\n")
    );
}

/// The check fails on a stage importing a front end, naming the file, the line and the rule.
#[test]
fn a_stage_importing_the_command_line_is_reported() {
    let module = vec!["fem".to_string(), "newton".to_string()];
    let code = code_only("use crate::mesh::Vec3;\nuse crate::cli::scenario::parse_sets;\n");
    let source = Source {
        relative: PathBuf::from("src/fem/newton.rs"),
        imports: imports_of(&code, &module),
        module,
    };
    let broken = violations(&[source]);
    assert_eq!(broken.len(), 1, "{broken:?}");
    assert!(
        broken[0].starts_with(
            "src/fem/newton.rs:2: `fem` imports `crate::cli::scenario::parse_sets`, but `fem` may import only [\"mesh\"]"
        ),
        "{}",
        broken[0]
    );
}

/// The exceptions are still needed: an exception no file uses any more is removed.
#[test]
fn every_exception_is_still_used() {
    let sources = read_sources();
    for (file, module, _) in EXCEPTIONS {
        let used = sources.iter().any(|s| {
            s.relative == Path::new(file)
                && s.imports
                    .iter()
                    .any(|i| i.path.first().map(String::as_str) == Some(module))
        });
        assert!(used, "{file} no longer imports `{module}`: remove its entry from EXCEPTIONS in tests/architecture.rs");
    }
}

/// The file graph: an edge from each file to each file it imports from. A module's own facade
/// (`mod.rs` re-exporting its children) is not an edge from the parent to its children.
fn file_graph(sources: &[Source]) -> BTreeMap<PathBuf, BTreeMap<PathBuf, usize>> {
    let files: BTreeMap<Vec<String>, PathBuf> = sources
        .iter()
        .map(|s| (s.module.clone(), s.relative.clone()))
        .collect();
    let mut graph: BTreeMap<PathBuf, BTreeMap<PathBuf, usize>> = BTreeMap::new();
    for source in sources {
        let edges = graph.entry(source.relative.clone()).or_default();
        for import in source.imports.iter().filter(|i| !i.reexport) {
            let Some(target) = file_of(&import.path, &files) else {
                continue;
            };
            let into_own_child =
                import.path.starts_with(&source.module) && import.path.len() > source.module.len();
            if target == source.relative || (into_own_child && is_facade(&source.relative)) {
                continue;
            }
            edges.entry(target).or_insert(import.line);
        }
    }
    graph
}

fn is_facade(file: &Path) -> bool {
    file.ends_with("mod.rs") || file.ends_with("lib.rs")
}

/// Strongly connected components of more than one file (Tarjan).
fn circles(graph: &BTreeMap<PathBuf, BTreeMap<PathBuf, usize>>) -> Vec<Vec<PathBuf>> {
    struct State<'g> {
        graph: &'g BTreeMap<PathBuf, BTreeMap<PathBuf, usize>>,
        index: BTreeMap<&'g PathBuf, usize>,
        low: BTreeMap<&'g PathBuf, usize>,
        stack: Vec<&'g PathBuf>,
        on_stack: BTreeSet<&'g PathBuf>,
        found: Vec<Vec<PathBuf>>,
    }
    fn visit<'g>(s: &mut State<'g>, v: &'g PathBuf) {
        let n = s.index.len();
        s.index.insert(v, n);
        s.low.insert(v, n);
        s.stack.push(v);
        s.on_stack.insert(v);
        let graph = s.graph;
        for w in graph.get(v).into_iter().flat_map(|e| e.keys()) {
            if !s.index.contains_key(w) {
                visit(s, w);
                let low = s.low[w].min(s.low[v]);
                s.low.insert(v, low);
            } else if s.on_stack.contains(w) {
                let low = s.index[w].min(s.low[v]);
                s.low.insert(v, low);
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                component.push(w.clone());
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                component.sort();
                s.found.push(component);
            }
        }
    }
    let mut state = State {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        found: Vec::new(),
    };
    for v in graph.keys() {
        if !state.index.contains_key(v) {
            visit(&mut state, v);
        }
    }
    state.found
}

#[test]
fn no_import_circle_between_files() {
    let sources = read_sources();
    let graph = file_graph(&sources);
    let kept: Vec<BTreeSet<&str>> = KEPT_CIRCLES
        .iter()
        .map(|(files, _)| files.iter().copied().collect())
        .collect();
    let mut found = Vec::new();
    for circle in circles(&graph) {
        let names: BTreeSet<&str> = circle.iter().map(|p| p.to_str().unwrap_or("?")).collect();
        if kept.contains(&names) {
            continue;
        }
        let lines: Vec<String> = circle
            .iter()
            .flat_map(|from| {
                graph[from]
                    .iter()
                    .filter(|(to, _)| circle.contains(to))
                    .map(move |(to, line)| {
                        format!("  {}:{line} imports {}", from.display(), to.display())
                    })
            })
            .collect();
        found.push(format!(
            "a circle of {} files (break it, or list it in KEPT_CIRCLES with the reason):\n{}",
            circle.len(),
            lines.join("\n")
        ));
    }
    assert!(found.is_empty(), "{}", found.join("\n"));
}

/// The checker itself: a `use` tree, comments and strings, `super::`.
#[test]
fn the_parser_reads_use_trees_and_skips_comments_and_strings() {
    let module = vec!["fem".to_string(), "newton".to_string()];
    let code = code_only(
        "use crate::{mesh::Vec3, rom::{self, eval::X}};\n// use crate::cli::x;\nlet s = \"crate::server::y\";\nlet p = super::problem::Problem::new();\nmod tests {\n    use super::*;\n}\n",
    );
    let paths: Vec<(usize, String)> = imports_of(&code, &module)
        .into_iter()
        .map(|i| (i.line, i.path.join("::")))
        .collect();
    assert_eq!(
        paths,
        vec![
            (1, "mesh::Vec3".to_string()),
            (1, "rom".to_string()),
            (1, "rom::eval::X".to_string()),
            (4, "fem::problem::Problem::new".to_string()),
            (6, "fem::newton".to_string()),
        ]
    );
}
