//! The library's layering (README, Architecture): a module imports only from layers below
//! it, and a plugin never imports another plugin, so there is no import cycle. The test reads
//! the sources: every `crate::<module>` path outside comments and `#[cfg(test)] mod tests`.
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The layers, lowest first.
const LAYERS: &[&[&str]] = &[
    &["fsutil", "plot", "seed", "sim"],
    &["terrain"],
    &["aircraft"],
    &["collision", "sites"],
    &["health"],
    &["episode"],
    &["observation", "controller"],
    &["vision", "dataset"],
    &["learn"],
    &["plugins"],
    &["scenario"],
    &["results"],
    &["app"],
    &["vecenv", "bench_support"],
    &["jobs"],
];

fn layer(module: &str) -> usize {
    LAYERS
        .iter()
        .position(|l| l.contains(&module))
        .unwrap_or_else(|| panic!("module `{module}` is in no layer of tests/layers.rs"))
}

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("source folder") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// (module, plugin) of a source file: `src/terrain/png.rs` is `terrain`, `plugins/mcts/x.rs`
/// is `plugins` with plugin `mcts`; the crate root and the binary have none.
fn module_of(rel: &Path) -> Option<(String, Option<String>)> {
    let parts: Vec<String> = rel
        .iter()
        .map(|c| c.to_string_lossy().into_owned())
        .collect();
    match parts.as_slice() {
        [top, rest @ ..] if top == "src" => match rest {
            [f] if f == "lib.rs" || f == "main.rs" => None,
            [f] => Some((f.trim_end_matches(".rs").to_string(), None)),
            [d, ..] => Some((d.clone(), None)),
            [] => None,
        },
        [top, rest @ ..] if top == "plugins" => match rest {
            [f] if f == "mod.rs" => None,
            [p, ..] => Some(("plugins".into(), Some(p.clone()))),
            [] => None,
        },
        _ => None,
    }
}

/// The modules (and plugins) a file's code names through `crate::`.
fn references(text: &str) -> BTreeSet<(String, Option<String>)> {
    let code: String = text
        .split("#[cfg(test)]\nmod tests")
        .next()
        .unwrap_or("")
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = BTreeSet::new();
    let mut rest = code.as_str();
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        let mut names: Vec<String> = Vec::new();
        if let Some(group) = rest.strip_prefix('{') {
            // `crate::{a, b::c}`: the first segment of each item.
            let end = group.find('}').unwrap_or(group.len());
            names.extend(
                group[..end]
                    .split(',')
                    .map(|s| s.trim().split("::").next().unwrap_or("").to_string()),
            );
        } else {
            let seg: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            names.push(seg);
        }
        for name in names {
            let mut segs = name.split("::").filter(|s| !s.is_empty());
            let Some(first) = segs.next() else { continue };
            if first == "prelude" || first.is_empty() {
                continue;
            }
            let plugin = (first == "plugins").then(|| segs.next().unwrap_or("").to_string());
            out.insert((first.to_string(), plugin));
        }
    }
    out
}

#[test]
fn every_module_imports_only_from_layers_below_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut all = Vec::new();
    files(&root.join("src"), &mut all);
    files(&root.join("plugins"), &mut all);
    let mut bad = Vec::new();
    let mut checked = 0;
    for f in &all {
        let rel = f.strip_prefix(root).expect("inside the crate");
        let Some((module, plugin)) = module_of(rel) else {
            continue;
        };
        checked += 1;
        let text = std::fs::read_to_string(f).expect("source");
        for (used, used_plugin) in references(&text) {
            if used == module {
                if used == "plugins" && used_plugin.is_some() && used_plugin != plugin {
                    bad.push(format!(
                        "{}: plugin `{}` uses plugin `{}`",
                        rel.display(),
                        plugin.clone().unwrap_or_default(),
                        used_plugin.clone().unwrap_or_default()
                    ));
                }
                continue;
            }
            if layer(&used) >= layer(&module) {
                bad.push(format!(
                    "{}: `{module}` (layer {}) uses `{used}` (layer {})",
                    rel.display(),
                    layer(&module),
                    layer(&used)
                ));
            }
        }
    }
    assert!(checked > 50, "only {checked} source files found");
    assert!(bad.is_empty(), "layering broken:\n{}", bad.join("\n"));
}

#[test]
fn the_reference_scan_sees_every_import_form() {
    let text = "use crate::aircraft::X;\nuse crate::{health::H, sim};\n// crate::jobs in a comment\n\
                fn f() { crate::plugins::mcts::plan(); }\n#[cfg(test)]\nmod tests { use crate::app; }";
    let got = references(text);
    let want: BTreeSet<(String, Option<String>)> = [
        ("aircraft".to_string(), None),
        ("health".to_string(), None),
        ("sim".to_string(), None),
        ("plugins".to_string(), Some("mcts".to_string())),
    ]
    .into_iter()
    .collect();
    assert_eq!(got, want);
}
