//! The layout's rules, read from the source: no import circle between the crate's files, no
//! layer naming one above it, and the front ends (`src/cli`, `src/serve`, `python/src`)
//! naming only `jobs`, `error` and `progress` of the library. Paths in code count (`use`
//! lines and paths written inline), comments and test modules do not.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type Module = Vec<String>;

/// Every `.rs` file under `dir`, with its module path relative to `dir`.
fn modules(dir: &Path) -> BTreeMap<Module, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                let rel = p.strip_prefix(dir).unwrap().with_extension("");
                let mut m: Module = rel
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect();
                if matches!(m.last().map(String::as_str), Some("mod" | "lib" | "main")) {
                    m.pop();
                }
                out.insert(m, p);
            }
        }
    }
    out
}

/// The source without comments and without a trailing `#[cfg(test)] mod tests`.
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let text = match text.find("#[cfg(test)]\nmod tests") {
        Some(k) => &text[..k],
        None => &text[..],
    };
    text.lines()
        .map(|l| l.find("//").map_or(l, |k| &l[..k]))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The `prefix::a::b::c` paths in `code` (`prefix` one of `crate`, `super`, `self`,
/// `phasedp`), each as its segments after the prefix, with the prefix.
fn paths<'a>(code: &'a str, prefixes: &[&'a str]) -> Vec<(&'a str, Vec<&'a str>)> {
    let bytes = code.as_bytes();
    let ident = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let mut out = Vec::new();
    for prefix in prefixes {
        let mut from = 0;
        while let Some(k) = code[from..].find(prefix) {
            let start = from + k;
            from = start + prefix.len();
            if start > 0 && ident(bytes[start - 1]) {
                continue;
            }
            let mut rest = &code[from..];
            let mut segments = Vec::new();
            while let Some(r) = rest.strip_prefix("::") {
                let end = r
                    .find(|c: char| !c.is_alphanumeric() && c != '_')
                    .unwrap_or(r.len());
                if end == 0 {
                    break;
                }
                segments.push(&r[..end]);
                rest = &r[end..];
            }
            if !segments.is_empty() || *prefix == "super" {
                out.push((*prefix, segments));
            }
        }
    }
    out
}

/// The longest module of `modules` that `segments` (below `base`) starts with.
fn resolve(
    modules: &BTreeMap<Module, PathBuf>,
    base: &[String],
    segments: &[&str],
) -> Option<Module> {
    (0..=segments.len())
        .rev()
        .map(|k| {
            let mut m = base.to_vec();
            m.extend(segments[..k].iter().map(|s| s.to_string()));
            m
        })
        .find(|m| modules.contains_key(m))
}

/// Each module's imports of other modules (not of its ancestors, which declare it).
fn edges(modules: &BTreeMap<Module, PathBuf>) -> BTreeMap<Module, BTreeSet<Module>> {
    let mut out = BTreeMap::new();
    for (m, path) in modules {
        let text = code(path);
        let mut to = BTreeSet::new();
        for (prefix, mut segments) in paths(&text, &["crate", "super", "self"]) {
            let mut base = match prefix {
                "crate" => Vec::new(),
                _ => m.clone(),
            };
            if prefix == "super" {
                base.pop();
                while segments.first() == Some(&"super") {
                    segments.remove(0);
                    base.pop();
                }
            }
            if let Some(t) = resolve(modules, &base, &segments) {
                let ancestor = t.len() < m.len() && m[..t.len()] == t[..];
                if &t != m && !ancestor {
                    to.insert(t);
                }
            }
        }
        out.insert(m.clone(), to);
    }
    out
}

fn name(m: &Module) -> String {
    if m.is_empty() {
        "crate".into()
    } else {
        m.join("::")
    }
}

/// The layer of a module: the solver lowest, then the models, the outputs, the door, and the
/// front ends. `None` for the crate's shared roots (error, progress, text, input).
fn layer(m: &Module) -> Option<usize> {
    match m.first().map(String::as_str) {
        Some("solver") => Some(0),
        Some("model") => Some(1),
        Some("output") => Some(2),
        Some("jobs") => Some(3),
        Some("cli" | "serve") => Some(4),
        _ => None,
    }
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn no_module_imports_one_that_imports_it_back() {
    let modules = modules(&src());
    let edges = edges(&modules);
    // A circle is a path from a module's import back to the module.
    let mut circles = Vec::new();
    for (m, to) in &edges {
        for t in to {
            let mut seen = BTreeSet::new();
            let mut stack = vec![(t.clone(), vec![m.clone(), t.clone()])];
            while let Some((at, trail)) = stack.pop() {
                if &at == m {
                    circles.push(trail.iter().map(name).collect::<Vec<_>>().join(" → "));
                    break;
                }
                if !seen.insert(at.clone()) {
                    continue;
                }
                for next in edges.get(&at).into_iter().flatten() {
                    let mut tr = trail.clone();
                    tr.push(next.clone());
                    stack.push((next.clone(), tr));
                }
            }
        }
    }
    assert!(
        circles.is_empty(),
        "import circles:\n{}",
        circles.join("\n")
    );
}

#[test]
fn no_layer_names_one_above_it() {
    let modules = modules(&src());
    let mut up = Vec::new();
    for (m, to) in edges(&modules) {
        for t in to {
            if let (Some(a), Some(b)) = (layer(&m), layer(&t)) {
                if b > a {
                    up.push(format!("{} → {}", name(&m), name(&t)));
                }
            }
        }
    }
    assert!(
        up.is_empty(),
        "imports of a higher layer:\n{}",
        up.join("\n")
    );
}

#[test]
fn the_front_ends_name_only_the_door() {
    const ALLOWED: &[&str] = &["jobs", "error", "progress", "Error", "Result"];
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut wrong = BTreeSet::new();
    for (dir, prefix) in [
        ("src/cli", "crate"),
        ("src/serve", "crate"),
        ("python/src", "phasedp"),
    ] {
        for path in modules(&root.join(dir)).values() {
            for (_, segments) in paths(&code(path), &[prefix]) {
                let first = segments[0];
                let front_end = matches!(first, "cli" | "serve");
                if !ALLOWED.contains(&first) && !front_end {
                    wrong.insert(format!(
                        "{}: {prefix}::{}",
                        path.display(),
                        segments.join("::")
                    ));
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "front ends naming the library below jobs:\n{}",
        wrong.into_iter().collect::<Vec<_>>().join("\n")
    );
}
