//! wpg-benches
