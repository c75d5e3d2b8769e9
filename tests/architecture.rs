//! The crate's shape: the folders of `src/` (one per part of the product) import
//! each other without cycles, so every arrow between parts points one way.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).expect("src/ is readable").flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    out
}

/// The folders named after `crate::` in `line` (comments skipped).
fn crate_paths<'a>(line: &'a str, folders: &BTreeSet<String>) -> Vec<&'a str> {
    let code = line.split("//").next().unwrap_or("");
    code.match_indices("crate::")
        .filter_map(|(at, _)| {
            let rest = &code[at + "crate::".len()..];
            let end = rest
                .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                .unwrap_or(rest.len());
            let name = &rest[..end];
            folders.contains(name).then_some(name)
        })
        .collect()
}

/// Folder -> the folders it imports from, with one file that does it.
fn folder_imports(src: &Path) -> BTreeMap<String, BTreeMap<String, PathBuf>> {
    let folders: BTreeSet<String> = fs::read_dir(src)
        .expect("src/ is readable")
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    let mut imports = BTreeMap::new();
    for folder in &folders {
        let mut uses: BTreeMap<String, PathBuf> = BTreeMap::new();
        for file in rust_files(&src.join(folder)) {
            let text = fs::read_to_string(&file).expect("a source file is text");
            for line in text.lines() {
                for other in crate_paths(line, &folders) {
                    if other != folder {
                        uses.entry(other.to_string())
                            .or_insert_with(|| file.clone());
                    }
                }
            }
        }
        imports.insert(folder.clone(), uses);
    }
    imports
}

/// A path of imports from `from` back to itself, if there is one.
fn cycle_through(
    from: &str,
    imports: &BTreeMap<String, BTreeMap<String, PathBuf>>,
) -> Option<Vec<String>> {
    let mut stack = vec![vec![from.to_string()]];
    let mut seen = BTreeSet::new();
    while let Some(path) = stack.pop() {
        let last = path.last().cloned().unwrap_or_default();
        for next in imports.get(&last).into_iter().flat_map(|m| m.keys()) {
            if next == from {
                let mut cycle = path.clone();
                cycle.push(next.clone());
                return Some(cycle);
            }
            if seen.insert(next.clone()) {
                let mut longer = path.clone();
                longer.push(next.clone());
                stack.push(longer);
            }
        }
    }
    None
}

#[test]
fn the_folders_of_src_import_each_other_without_cycles() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let imports = folder_imports(&src);
    assert!(imports.len() > 5, "the folders were found: {imports:?}");
    let cycles: Vec<String> = imports
        .keys()
        .filter_map(|folder| cycle_through(folder, &imports))
        .map(|cycle| {
            let hops: Vec<String> = cycle
                .windows(2)
                .map(|w| format!("{} -> {} ({})", w[0], w[1], imports[&w[0]][&w[1]].display()))
                .collect();
            hops.join(", ")
        })
        .collect();
    assert!(
        cycles.is_empty(),
        "import cycles between folders:\n{}",
        cycles.join("\n")
    );
}

#[test]
fn the_cycle_finder_sees_a_cycle() {
    // The check above can fail: a two-folder cycle is found.
    let mut imports = BTreeMap::new();
    let file = PathBuf::from("x.rs");
    imports.insert(
        "a".to_string(),
        BTreeMap::from([("b".to_string(), file.clone())]),
    );
    imports.insert("b".to_string(), BTreeMap::from([("a".to_string(), file)]));
    assert_eq!(
        cycle_through("a", &imports),
        Some(vec!["a".to_string(), "b".to_string(), "a".to_string()])
    );
    let folders = BTreeSet::from(["ptu".to_string()]);
    assert_eq!(
        crate_paths("use crate::ptu::X; // crate::sim", &folders),
        vec!["ptu"]
    );
}
