//! The outputs stage: the JSON objects of DESIGN.md ("Output objects"), stdout, the UNIX socket.

pub mod objects;

pub use objects::Object;
