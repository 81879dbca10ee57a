fn main() {
    println!(
        "cargo:rustc-link-arg-bins=-Wl,-z,max-page-size=0x200000,-z,separate-loadable-segments"
    );
}
