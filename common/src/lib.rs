//! Shared vocabulary of the hybrid walking pattern generator (Ruscelli et al. 2021):
//! messages ([`msgs`]), the one wire codec ([`wire`]), every key expression ([`keys`]),
//! configuration files ([`config`]), planar geometry ([`geometry`]) and tick-continuity
//! bookkeeping ([`seq`]), and the interface of a pipeline stage ([`stage`]). No network code
//! lives here.

pub mod config;
pub mod geometry;
pub mod keys;
pub mod msgs;
pub mod rng;
pub mod robot;
pub mod seq;
pub mod stage;
pub mod wire;
