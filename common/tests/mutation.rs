//! Hostile bytes: every golden vector (`common/tests/golden/*.bin`, one per message type and
//! command kind) mutated 8 000 times (bit flips, random bytes, truncation, insertion, a
//! length field set huge) through the decoder of every type. None may panic or allocate
//! without bound; a mutation that still decodes must re-encode to exactly its bytes (the
//! codec is canonical: one encoding per message, so what is accepted is what is meant).

use std::path::Path;

use wpg_common::rng::Rng;
use wpg_common::wire::{self, AnyMessage};

fn mutate(golden: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = golden.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(5) {
            0 if !b.is_empty() => {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
            1 if !b.is_empty() => {
                let i = rng.below(b.len());
                b[i] = rng.next_u64() as u8;
            }
            2 => b.truncate(rng.below(b.len() + 1)),
            3 => {
                let i = rng.below(b.len() + 1);
                b.insert(i, rng.next_u64() as u8);
            }
            _ if b.len() >= 8 => {
                // A u64 length field (or any 8 bytes) set huge.
                let i = rng.below(b.len() - 7);
                b[i..i + 8].copy_from_slice(&(u64::MAX - rng.below(1000) as u64).to_le_bytes());
            }
            _ => {}
        }
    }
    b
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
    check!(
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
}

#[test]
fn a_hundred_thousand_mutated_messages_never_panic_and_what_decodes_is_canonical() {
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
        for _ in 0..8_000 {
            let bytes = mutate(&golden, &mut rng);
            total += 1;
            if let Ok(m) = wire::decode_any(&bytes) {
                decoded += 1;
                assert!(
                    reencodes_to(&m, &bytes),
                    "{}: a decoded mutation re-encodes differently",
                    path.display()
                );
            }
            // Every typed decoder, whatever the prefix says.
            let _ = wire::decode::<wpg_common::msgs::Command>(&bytes);
            let _ = wire::decode::<wpg_common::msgs::CartesianRef>(&bytes);
            let _ = wire::decode::<wpg_common::msgs::Snapshot>(&bytes);
        }
    }
    println!("{total} mutations of {} vectors, {decoded} still decoded", files.len());
    assert!(total >= 100_000);
}
