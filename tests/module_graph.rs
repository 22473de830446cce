//! No module of any crate imports a module that imports it back, directly or through
//! others.
//!
//! The graph of each library crate under `crates/` (and of the umbrella's `src/`): a node
//! per file module (`src/render/table.rs` is `render::table`, `src/render/mod.rs` is
//! `render`, `src/lib.rs` the crate root), an edge from a module to each module whose
//! items it names through `crate::…`, `super::…` or `self::…` paths, in `use` items or in
//! code. A path names the deepest module it reaches (`crate::render::number::opt` →
//! `render::number`; `crate::run` → the root, which re-exports it). Comments (doc links
//! included) and string literals are not read; `mod` declarations are not edges, and an
//! inline module (`mod tests { … }`) belongs to its file.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A crate's modules: module path (`""` for the root) → source text.
type Modules = BTreeMap<String, String>;

/// The file modules of the crate whose sources are in `src`.
fn modules(src: &Path) -> Modules {
    let mut out = Modules::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.expect("a directory entry").path())
            .collect();
        entries.sort();
        for path in entries {
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().and_then(|e| e.to_str()) != Some("rs") {
                continue;
            }
            let rel = path.strip_prefix(src).expect("under src");
            let mut parts: Vec<String> = rel
                .with_extension("")
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            match parts.last().map(String::as_str) {
                Some("lib") if parts.len() == 1 => parts.clear(),
                // A binary's root is a crate of its own; it names the library by its name.
                Some("main") if parts.len() == 1 => continue,
                Some("mod") => {
                    parts.pop();
                }
                _ => {}
            }
            let text = std::fs::read_to_string(&path).expect("a source file");
            out.insert(parts.join("::"), text);
        }
    }
    out
}

/// The code of a source file without comments and string or character literals.
fn code_only(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if b.get(i + 1) == Some(&b'*') => {
                let mut depth = 0;
                while i < b.len() {
                    if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                        depth += 1;
                        i += 2;
                    } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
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
            b'r' if matches!(b.get(i + 1), Some(b'"' | b'#'))
                && !b[..i]
                    .last()
                    .is_some_and(|c| c.is_ascii_alphanumeric() || *c == b'_') =>
            {
                // A raw string r"…", r#"…"#.
                let mut j = i + 1;
                let mut hashes = 0;
                while b.get(j) == Some(&b'#') {
                    hashes += 1;
                    j += 1;
                }
                if b.get(j) != Some(&b'"') {
                    out.push('r');
                    i += 1;
                    continue;
                }
                j += 1;
                loop {
                    if j >= b.len() {
                        break;
                    }
                    if b[j] == b'"'
                        && b[j + 1..]
                            .iter()
                            .take(hashes)
                            .filter(|&&c| c == b'#')
                            .count()
                            == hashes
                    {
                        j += 1 + hashes;
                        break;
                    }
                    j += 1;
                }
                out.push_str("\"\"");
                i = j;
            }
            b'"' => {
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    i += if b[i] == b'\\' { 2 } else { 1 };
                }
                i += 1;
                out.push_str("\"\"");
            }
            b'\'' => {
                // A character literal ('"', '\''), or a lifetime ('a), kept as it is.
                let lit = match (b.get(i + 1), b.get(i + 2), b.get(i + 3)) {
                    (Some(b'\\'), _, _) => {
                        b[i + 3..].iter().position(|&c| c == b'\'').map(|p| p + 4)
                    }
                    (Some(_), Some(b'\''), _) => Some(3),
                    _ => None,
                };
                match lit {
                    Some(n) => {
                        out.push_str("' '");
                        i += n;
                    }
                    None => {
                        out.push('\'');
                        i += 1;
                    }
                }
            }
            // Not an identifier of a path (the text is read byte by byte).
            c if c >= 0x80 => {
                out.push(' ');
                i += 1;
            }
            c => {
                out.push(c as char);
                i += 1;
            }
        }
    }
    out
}

/// Splits `a::{b, c::{d, e}}` into `a::b`, `a::c::d`, `a::c::e`.
fn expand(tree: &str) -> Vec<String> {
    let tree = tree.trim();
    let Some(open) = tree.find('{') else {
        return vec![tree.to_string()];
    };
    let prefix = tree[..open].trim();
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
        .filter(|p| !p.trim().is_empty())
        .flat_map(expand)
        .map(|p| format!("{prefix}{p}"))
        .collect()
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// The paths a module's code names: every `use` item expanded, and every path in code
/// that starts with `crate`, `super` or `self`. Each comes with the inline modules it sits
/// in (`["tests"]` inside `mod tests { … }`), for `super` and `self`.
fn paths(code: &str) -> Vec<(Vec<String>, String)> {
    let mut out = Vec::new();
    let mut inline: Vec<(String, usize)> = Vec::new(); // (name, brace depth inside it)
    let mut depth = 0usize;
    let chars: Vec<char> = code.chars().collect();
    let mut i = 0;
    let word_at =
        |i: usize| -> String { chars[i..].iter().take_while(|c| is_ident(**c)).collect() };
    while i < chars.len() {
        let c = chars[i];
        if c == '{' {
            depth += 1;
            i += 1;
            continue;
        }
        if c == '}' {
            if inline.last().is_some_and(|(_, d)| *d == depth) {
                inline.pop();
            }
            depth = depth.saturating_sub(1);
            i += 1;
            continue;
        }
        if !is_ident(c) || (i > 0 && (is_ident(chars[i - 1]) || chars[i - 1] == ':')) {
            i += 1;
            continue;
        }
        let word = word_at(i);
        let end = i + word.chars().count();
        let scope: Vec<String> = inline.iter().map(|(n, _)| n.clone()).collect();
        match word.as_str() {
            "mod" => {
                // `mod name {`: an inline module; `mod name;` declares a file.
                let rest: String = chars[end..].iter().collect();
                let rest = rest.trim_start();
                let name: String = rest.chars().take_while(|c| is_ident(*c)).collect();
                let after = rest[name.len()..].trim_start();
                if !name.is_empty() && after.starts_with('{') {
                    inline.push((name, depth + 1));
                }
                i = end;
            }
            "use" => {
                let stop = chars[end..]
                    .iter()
                    .position(|&c| c == ';')
                    .map_or(chars.len(), |p| end + p);
                let tree: String = chars[end..stop].iter().collect();
                for p in expand(&tree) {
                    let p: String = p.split_whitespace().collect::<Vec<_>>().join(" ");
                    let p = p.split(" as ").next().unwrap_or("").trim().to_string();
                    if p.starts_with("crate::")
                        || p.starts_with("super::")
                        || p.starts_with("self::")
                    {
                        out.push((scope.clone(), p));
                    }
                }
                i = stop;
            }
            "crate" | "super" | "self" if chars[end..].starts_with(&[':', ':']) => {
                let mut j = end;
                while chars[j..].starts_with(&[':', ':'])
                    && chars.get(j + 2).is_some_and(|c| is_ident(*c))
                {
                    j += 2;
                    j += chars[j..].iter().take_while(|c| is_ident(**c)).count();
                }
                out.push((scope, chars[i..j].iter().collect()));
                i = j;
            }
            _ => i = end,
        }
    }
    out
}

/// The module a path names, from the module `at` (with its inline modules `scope`).
fn target(modules: &Modules, at: &str, scope: &[String], path: &str) -> String {
    let mut segs: Vec<&str> = path.split("::").map(str::trim).collect();
    let mut base: Vec<String> = if at.is_empty() {
        Vec::new()
    } else {
        at.split("::").map(String::from).collect()
    };
    base.extend(scope.iter().cloned());
    let mut resolved: Vec<String> = match segs.first().copied() {
        Some("crate") => {
            segs.remove(0);
            Vec::new()
        }
        Some("self") => {
            segs.remove(0);
            base
        }
        _ => {
            while segs.first() == Some(&"super") {
                segs.remove(0);
                base.pop();
            }
            base
        }
    };
    // The deepest file module the path reaches (inline modules belong to their file).
    let file_of = |parts: &[String]| -> Option<String> {
        (0..=parts.len())
            .rev()
            .map(|n| parts[..n].join("::"))
            .find(|m| modules.contains_key(m))
    };
    let mut best = file_of(&resolved).unwrap_or_default();
    for s in segs {
        if s == "*" || s == "self" || s.is_empty() {
            break;
        }
        resolved.push(s.to_string());
        let m = resolved.join("::");
        if modules.contains_key(&m) {
            best = m;
        }
    }
    best
}

/// The import graph: module → the modules it names (itself left out).
fn graph(modules: &Modules) -> BTreeMap<String, BTreeSet<String>> {
    modules
        .iter()
        .map(|(m, text)| {
            let edges = paths(&code_only(text))
                .into_iter()
                .map(|(scope, p)| target(modules, m, &scope, &p))
                .filter(|t| t != m)
                .collect();
            (m.clone(), edges)
        })
        .collect()
}

/// Every cycle of the graph, each once, as its modules in order.
fn cycles(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
        found: &mut BTreeSet<Vec<String>>,
    ) {
        if let Some(at) = path.iter().position(|n| n == node) {
            let mut cycle = path[at..].to_vec();
            let first = cycle
                .iter()
                .enumerate()
                .min_by_key(|(_, n)| *n)
                .map_or(0, |(i, _)| i);
            cycle.rotate_left(first);
            found.insert(cycle);
            return;
        }
        if done.contains(node) {
            return;
        }
        path.push(node.to_string());
        for next in graph.get(node).into_iter().flatten() {
            visit(next, graph, path, done, found);
        }
        path.pop();
        done.insert(node.to_string());
    }
    let mut found = BTreeSet::new();
    let mut done = BTreeSet::new();
    for node in graph.keys() {
        visit(node, graph, &mut Vec::new(), &mut done, &mut found);
    }
    found.into_iter().collect()
}

/// The graph between the children of module `parent` (`""`: the root's), each child
/// standing for its whole subtree: `commands → episode` when any module under `commands`
/// names one under `episode`.
fn between_children(
    graph: &BTreeMap<String, BTreeSet<String>>,
    parent: &str,
) -> BTreeMap<String, BTreeSet<String>> {
    let child = |m: &str| -> Option<String> {
        let rest = if parent.is_empty() {
            m
        } else {
            m.strip_prefix(parent)?.strip_prefix("::")?
        };
        let first = rest.split("::").next().filter(|c| !c.is_empty())?;
        Some(if parent.is_empty() {
            first.to_string()
        } else {
            format!("{parent}::{first}")
        })
    };
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (from, tos) in graph {
        let Some(a) = child(from) else { continue };
        let edges = out.entry(a.clone()).or_default();
        for to in tos {
            if let Some(b) = child(to).filter(|b| *b != a) {
                edges.insert(b);
            }
        }
    }
    out
}

/// The circles of a crate's modules: between files, and between the subtrees of each
/// module's children.
fn circles(modules: &Modules) -> Vec<Vec<String>> {
    let g = graph(modules);
    let mut found: BTreeSet<Vec<String>> = cycles(&g).into_iter().collect();
    for parent in modules.keys() {
        found.extend(cycles(&between_children(&g, parent)));
    }
    found.into_iter().collect()
}

fn show(cycle: &[String]) -> String {
    let name = |m: &String| {
        if m.is_empty() {
            "(root)".to_string()
        } else {
            m.clone()
        }
    };
    let mut parts: Vec<String> = cycle.iter().map(name).collect();
    parts.push(name(&cycle[0]));
    parts.join(" → ")
}

#[test]
fn no_crate_has_a_module_import_circle() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut srcs = vec![root.join("src")];
    let mut crates: Vec<PathBuf> = std::fs::read_dir(root.join("crates"))
        .expect("crates/")
        .map(|e| e.expect("an entry").path().join("src"))
        .filter(|p| p.join("lib.rs").exists())
        .collect();
    crates.sort();
    srcs.extend(crates);
    let mut checked = 0;
    let mut problems = Vec::new();
    for src in &srcs {
        let modules = modules(src);
        checked += modules.len();
        for c in circles(&modules) {
            problems.push(format!("{}: {}", src.display(), show(&c)));
        }
    }
    assert!(checked > 60, "only {checked} modules found");
    assert!(
        problems.is_empty(),
        "import circles:\n{}",
        problems.join("\n")
    );
}

/// The checker finds what it must: the circle adp-cli had (`commands → episode → replay →
/// commands`: `commands::replay` names `episode`, which names `replay`, which names an
/// item of `commands`), a circle between two files through a `super` path and a grouped
/// `use`, and no circle in comments, strings, `mod` declarations or a test module's
/// `use super::*`.
#[test]
fn the_checker_sees_circles_and_only_circles() {
    let tree = |files: &[(&str, &str)]| -> Modules {
        files
            .iter()
            .map(|(m, t)| (m.to_string(), t.to_string()))
            .collect()
    };
    let adp_cli = tree(&[
        ("", "pub mod commands;\npub mod episode;\npub mod replay;"),
        ("commands", "pub mod replay;\npub fn refuse_directory() {}"),
        (
            "commands::replay",
            "use crate::{episode::{self, Report}, cli};",
        ),
        ("episode", "fn f() { let r = crate::replay::replay(); }"),
        (
            "replay",
            "fn g() -> R { crate::commands::refuse_directory(p)?; }",
        ),
        ("cli", ""),
    ]);
    let g = graph(&adp_cli);
    assert_eq!(
        g["commands::replay"],
        BTreeSet::from(["episode".to_string(), "cli".into()])
    );
    assert!(cycles(&g).is_empty(), "no circle between files");
    assert_eq!(
        circles(&adp_cli),
        vec![vec![
            "commands".to_string(),
            "episode".into(),
            "replay".into()
        ]]
    );
    let files = tree(&[
        ("", "pub mod a;\npub mod b;"),
        ("a", "pub mod c;"),
        ("a::c", "use super::super::b::X;"),
        ("b", "use crate::{a::{c::{self, Y}}};"),
    ]);
    assert_eq!(
        cycles(&graph(&files)),
        vec![vec!["a::c".to_string(), "b".into()]]
    );
    let quiet = tree(&[
        ("", "pub mod a;\npub mod b;\n//! see [`crate::b::x`]"),
        (
            "a",
            "/// [`crate::b`]\nuse crate::b::x; // crate::b\nfn t() { let s = \"crate::b::y\"; let c = '\"'; let q = '\\''; }\nmod tests {\n    use super::*;\n    use crate::a::z;\n}",
        ),
        (
            "b",
            "/* crate::a::q */\nconst S: &str = r#\"use crate::a;\"#;\nfn f<'a>(x: &'a str) {}\nmod inner { use super::super::b::f; }",
        ),
    ]);
    let g = graph(&quiet);
    assert_eq!(g["a"], BTreeSet::from(["b".to_string()]));
    assert!(g["b"].is_empty(), "{:?}", g["b"]);
    assert!(circles(&quiet).is_empty());
}
