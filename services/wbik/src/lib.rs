//! wbik
