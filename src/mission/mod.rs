//! The domain: missions (what to cover, with which boats, how), their
//! control loop, and the conversion between mission types and stored rows.

pub mod runtime;
pub mod spec;
