//! Table files: deterministic, round-trip exact, and every kind of damage refused with a
//! message that names the file and the regenerating command.

use std::path::Path;

use chameleon::mpc::problem::RawProblem;
use chameleon::mpc::table::{Table, TableError, VERSION};

fn raw(file: &str) -> RawProblem {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/problems")
        .join(file);
    toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn refused(bytes: &[u8], expected: Option<&RawProblem>, why: &str) {
    let path = Path::new("mpc_tables/x.json");
    match Table::from_bytes(bytes, path, expected) {
        Err(e @ TableError::Invalid { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("mpc_tables/x.json"), "{msg}");
            assert!(msg.contains("chameleon tables generate"), "{msg}");
            assert!(msg.contains(why), "expected {why:?} in {msg}");
        }
        Err(e) => panic!("wrong error kind: {e}"),
        Ok(_) => panic!("accepted a damaged table ({why})"),
    }
}

#[test]
fn generation_is_deterministic_and_round_trips() {
    let p = raw("double_integrator_lqr.toml");
    let a = Table::generate(&p).unwrap().table;
    let b = Table::generate(&p).unwrap().table;
    assert_eq!(a.to_bytes(), b.to_bytes());
    assert_eq!(a.header.regions, 25);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("di.json");
    a.write(&file).unwrap();
    let back = Table::load(&file, Some(&p)).unwrap();
    assert_eq!(back.to_bytes(), a.to_bytes());
    let mut u1 = [0.0];
    let mut u2 = [0.0];
    for x in [[0.5, -0.3], [3.0, -1.0], [-4.0, 2.5], [9.0, 9.0]] {
        assert_eq!(
            a.law().evaluate(&x, &mut u1),
            back.law().evaluate(&x, &mut u2)
        );
        assert_eq!(u1, u2);
    }
}

#[test]
fn damaged_tables_are_refused() {
    let p = raw("double_integrator_free.toml");
    let t = Table::generate(&p).unwrap().table;
    let bytes = t.to_bytes();
    let nl = bytes.iter().position(|&b| b == b'\n').unwrap();
    // A flipped digit in the body.
    let mut flipped = bytes.clone();
    let k = nl + 1 + (bytes.len() - nl) / 2;
    let pos = (k..bytes.len())
        .find(|&i| bytes[i].is_ascii_digit())
        .unwrap();
    flipped[pos] = if bytes[pos] == b'1' { b'2' } else { b'1' };
    refused(&flipped, None, "checksum");
    refused(&bytes[..bytes.len() - 40], None, "truncated");
    refused(&bytes[..nl / 2], None, "truncated");
    refused(b"", None, "truncated");
    refused(b"\x00\xff garbage\n", None, "UTF-8");
    let (this, next) = (VERSION, VERSION + 1);
    let other_version = String::from_utf8(bytes.clone()).unwrap().replacen(
        &format!("\"version\":{this}"),
        &format!("\"version\":{next}"),
        1,
    );
    refused(other_version.as_bytes(), None, &format!("version {next}"));
    let mut other = p.clone();
    other.horizon = 4;
    refused(&bytes, Some(&other), "fingerprint");
    // The body checks out but the header's problem was edited: the fingerprint catches it.
    let edited =
        String::from_utf8(bytes.clone())
            .unwrap()
            .replacen("\"horizon\":5", "\"horizon\":6", 1);
    refused(edited.as_bytes(), None, "fingerprint");
    assert!(Table::from_bytes(&bytes, Path::new("x"), Some(&p)).is_ok());
}
