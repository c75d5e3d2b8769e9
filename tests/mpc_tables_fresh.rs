//! The committed tables in `mpc_tables/` are what the generator makes from
//! `config/problems/` today, byte for byte (generation is deterministic).
//!
//! After a deliberate change, regenerate them with
//! `MPC_REGENERATE=1 cargo test --test tests mpc_tables_fresh::` (or `chameleon tables generate
//! --problem config/problems/NAME.toml --out mpc_tables` once the binary is wired).

use std::path::Path;

use chameleon::mpc::problem::RawProblem;
use chameleon::mpc::table::Table;

#[test]
fn committed_tables_are_up_to_date() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let regenerate = std::env::var_os("MPC_REGENERATE").is_some();
    let mut names: Vec<_> = std::fs::read_dir(root.join("config/problems"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    names.sort();
    assert!(!names.is_empty());
    for problem in names {
        let raw: RawProblem = toml::from_str(&std::fs::read_to_string(&problem).unwrap()).unwrap();
        let g = Table::generate(&raw).unwrap();
        let file = root.join("mpc_tables").join(format!("{}.json", raw.name));
        eprintln!(
            "{}: {} regions, {} laws, {:.2} s",
            raw.name, g.table.header.regions, g.table.header.laws, g.seconds
        );
        if regenerate {
            std::fs::create_dir_all(root.join("mpc_tables")).unwrap();
            g.table.write(&file).unwrap();
            continue;
        }
        let committed = std::fs::read(&file).unwrap_or_else(|e| {
            panic!("{}: {e}; regenerate with MPC_REGENERATE=1", file.display())
        });
        assert!(
            committed == g.table.to_bytes(),
            "{} is stale; regenerate with MPC_REGENERATE=1 cargo test --test tests mpc_tables_fresh::",
            file.display()
        );
        // And it loads against its own problem.
        Table::load(&file, Some(&raw)).unwrap();
    }
}

/// The head tables of `config/default.toml` (the ones compiled into the binary) are what the
/// generator makes from it today, byte for byte, and load for that configuration.
#[test]
fn committed_head_tables_are_up_to_date() {
    use chameleon::mpc::head::{HeadTables, distinct_problems, file_name};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let regenerate = std::env::var_os("MPC_REGENERATE").is_some();
    let config = chameleon::config::Config::embedded_default().unwrap();
    for raw in distinct_problems(&config).unwrap() {
        let g = Table::generate(&raw).unwrap();
        let file = root.join("mpc_tables").join(file_name(&raw));
        eprintln!(
            "{}: {} regions, {} laws, {:.2} s",
            file.display(),
            g.table.header.regions,
            g.table.header.laws,
            g.seconds
        );
        if regenerate {
            g.table.write(&file).unwrap();
            continue;
        }
        let committed = std::fs::read(&file).unwrap_or_else(|e| {
            panic!("{}: {e}; regenerate with MPC_REGENERATE=1", file.display())
        });
        assert!(
            committed == g.table.to_bytes(),
            "{} is stale; regenerate with MPC_REGENERATE=1 cargo test --test tests mpc_tables_fresh::",
            file.display()
        );
    }
    if !regenerate {
        // The compiled-in copies are the committed files.
        HeadTables::load(&config).unwrap();
    }
}
