//! The head tables of `config/default.toml`, compiled in (`include_bytes!` of `mpc_tables/`),
//! so the binary runs the default head without a tables directory. The list is checked by
//! `tests/mpc_tables_fresh.rs`: after changing the default configuration, regenerate with
//! `chameleon tables generate --config config/default.toml --out mpc_tables` and update the
//! file names here (the command prints them).

/// `(file name, bytes)` of every default head table.
pub static TABLES: &[(&str, &[u8])] = &[
    (
        "pursuit-503d231502969576.json",
        include_bytes!("../../mpc_tables/pursuit-503d231502969576.json"),
    ),
    (
        "saccade_fallback_pan-72511e3bcb360e79.json",
        include_bytes!("../../mpc_tables/saccade_fallback_pan-72511e3bcb360e79.json"),
    ),
    (
        "saccade_fallback_tilt-248aaa386267c959.json",
        include_bytes!("../../mpc_tables/saccade_fallback_tilt-248aaa386267c959.json"),
    ),
    (
        "saccade_n1-eee61c6d86372c5c.json",
        include_bytes!("../../mpc_tables/saccade_n1-eee61c6d86372c5c.json"),
    ),
    (
        "saccade_n2-aa33bdb79c759270.json",
        include_bytes!("../../mpc_tables/saccade_n2-aa33bdb79c759270.json"),
    ),
    (
        "saccade_n3-94339073887c34ac.json",
        include_bytes!("../../mpc_tables/saccade_n3-94339073887c34ac.json"),
    ),
    (
        "saccade_n4-2b96c2d65f686b18.json",
        include_bytes!("../../mpc_tables/saccade_n4-2b96c2d65f686b18.json"),
    ),
];
