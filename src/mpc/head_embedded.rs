//! The head tables of `config/default.toml`, compiled in (`include_bytes!` of `mpc_tables/`),
//! so the binary runs the default head without a tables directory. The list is checked by
//! `tests/mpc_tables_fresh.rs`: after changing the default configuration, regenerate with
//! `chameleon tables generate --config config/default.toml --out mpc_tables` and update the
//! file names here (the command prints them).

/// `(file name, bytes)` of every default head table.
pub(crate) static TABLES: &[(&str, &[u8])] = &[
    (
        "pursuit-672d67d31985c733.json",
        include_bytes!("../../mpc_tables/pursuit-672d67d31985c733.json"),
    ),
    (
        "saccade_n1-2cbcce6bb78efefe.json",
        include_bytes!("../../mpc_tables/saccade_n1-2cbcce6bb78efefe.json"),
    ),
    (
        "saccade_n2-f4217857f5aaeb9e.json",
        include_bytes!("../../mpc_tables/saccade_n2-f4217857f5aaeb9e.json"),
    ),
    (
        "saccade_n3-c2aad16fc0cbb05a.json",
        include_bytes!("../../mpc_tables/saccade_n3-c2aad16fc0cbb05a.json"),
    ),
    (
        "saccade_n4-3587d277beeb03b2.json",
        include_bytes!("../../mpc_tables/saccade_n4-3587d277beeb03b2.json"),
    ),
];
