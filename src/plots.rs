//! PNG figures of a run (placeholder until the plotting commit lands).
