//! The head tables of `config/default.toml`, compiled in (`include_bytes!` of `mpc_tables/`),
//! so the binary runs the default head without a tables directory. The list is checked by
//! `tests/mpc_tables_fresh.rs`: after changing the default configuration, regenerate with
//! `chameleon tables generate --config config/default.toml --out mpc_tables` and update the
//! file names here (the command prints them).

/// `(file name, bytes)` of every default head table.
pub static TABLES: &[(&str, &[u8])] = &[
    (
        "pursuit-05fc073ebc241a65.json",
        include_bytes!("../../mpc_tables/pursuit-05fc073ebc241a65.json"),
    ),
    (
        "saccade_fallback_pan-d2ca71bf3afc3443.json",
        include_bytes!("../../mpc_tables/saccade_fallback_pan-d2ca71bf3afc3443.json"),
    ),
    (
        "saccade_fallback_tilt-6f9e70f0cfde79dd.json",
        include_bytes!("../../mpc_tables/saccade_fallback_tilt-6f9e70f0cfde79dd.json"),
    ),
    (
        "saccade_n1-fb81b4d14184320b.json",
        include_bytes!("../../mpc_tables/saccade_n1-fb81b4d14184320b.json"),
    ),
];
