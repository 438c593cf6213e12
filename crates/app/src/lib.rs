//! The thin wiring of membrane: pipelines built from config, and the `membrane` binary's commands.
#![warn(missing_docs)]
