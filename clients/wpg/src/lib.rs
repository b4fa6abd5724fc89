//! wpg
