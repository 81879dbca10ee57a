//! The outputs stage: the JSON objects of docs/interfaces.md ("Output objects"), stdout, the UNIX socket.

pub mod objects;
pub mod request;
pub mod socket;
pub mod stdout;
pub mod text;

pub use objects::Object;
pub use socket::{Server, ServerOptions, SocketError};
pub use stdout::StdoutWriter;
