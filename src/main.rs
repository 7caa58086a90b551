//! The `vkem` binary: the command line of [`vkem::cli`].

fn main() {
    vkem::cli::main();
}
