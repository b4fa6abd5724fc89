//! wpg-tests
