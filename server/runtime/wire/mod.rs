//! What the runtime's tasks make, in the form the wire carries it: the live map's changed
//! tiles and the traversability network's verdicts. `protocol` re-exports them among the
//! server's messages; they live here so that the runtime never imports from `protocol`.

pub mod map;
pub mod traversability;
