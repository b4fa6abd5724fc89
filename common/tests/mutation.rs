//! Hostile bytes: every golden vector (`common/tests/golden/*.bin`, one per message type and
//! command kind) mutated 100 000 times (`Rng::mutate`: bit flips, random bytes, truncation,
//! insertion, a length field set huge) through the decoder of every type. None may panic or allocate
//! without bound; a mutation that still decodes must re-encode to exactly its bytes (the
//! codec is canonical: one encoding per message, so what is accepted is what is meant).

use std::path::Path;

use wpg_common::rng::Rng;
use wpg_common::wire::{self, AnyMessage};

/// `$then!(…)` with every message type.
macro_rules! every_type {
    ($then:ident) => {
        $then!(
            Tick,
            Command,
            CommandAck,
            GaitState,
            LateralInput,
            CartesianRef,
            JointState,
            RobotInfo,
            Snapshot,
            ServiceStatus,
            SimState
        )
    };
}

/// What decoded, encoded again: the same bytes.
fn reencodes_to(m: &AnyMessage, bytes: &[u8]) -> bool {
    macro_rules! check {
        ($($ty:ident),*) => {
            match m {
                $(AnyMessage::$ty(v) => wire::encode(&**v) == bytes,)*
            }
        };
    }
    every_type!(check)
}

/// Every typed decoder, whatever the bytes' type prefix says.
fn decode_as_every_type(bytes: &[u8]) {
    use wpg_common::msgs::*;
    macro_rules! each {
        ($($ty:ident),*) => { $(let _ = wire::decode::<$ty>(bytes);)* };
    }
    every_type!(each);
}

#[test]
fn a_hundred_thousand_mutations_of_every_message_never_panic_and_what_decodes_is_canonical() {
    const PER_VECTOR: usize = 100_000;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bin"))
        .collect();
    files.sort();
    assert!(files.len() >= 11, "{files:?}");
    let mut rng = Rng::new(0x5EED);
    let (mut total, mut decoded) = (0usize, 0usize);
    for path in &files {
        let golden = std::fs::read(path).unwrap();
        assert!(wire::decode_any(&golden).is_ok(), "{} decodes", path.display());
        for _ in 0..PER_VECTOR {
            let bytes = rng.mutate(&golden);
            total += 1;
            if let Ok(m) = wire::decode_any(&bytes) {
                decoded += 1;
                assert!(
                    reencodes_to(&m, &bytes),
                    "{}: a decoded mutation re-encodes differently",
                    path.display()
                );
            }
            decode_as_every_type(&bytes);
        }
    }
    println!("{total} mutations of {} vectors, {decoded} still decoded", files.len());
}
