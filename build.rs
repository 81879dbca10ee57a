//! Says when an x86-64 build lacks the flag `.cargo/config.toml` gives there (LLVM's machine
//! scheduler off, benches/PERFORMANCE.md, thirteenth round): a `RUSTFLAGS` in the environment
//! replaces that list, and the only sign would be a slower kernel. The results are the same
//! either way.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo::rustc-check-cfg=cfg(m6e_misched_off)");
    let flags = std::env::var("CARGO_ENCODED_RUSTFLAGS").unwrap_or_default();
    if flags
        .split('\x1f')
        .any(|f| f.ends_with("-enable-misched=false"))
    {
        println!("cargo:rustc-cfg=m6e_misched_off");
    } else if std::env::var("CARGO_CFG_TARGET_ARCH").as_deref() == Ok("x86_64") {
        println!(
            "cargo:warning=built without `-C llvm-args=-enable-misched=false` (.cargo/config.toml; \
             a RUSTFLAGS in the environment replaces it): the side-by-side UKF kernel runs about \
             a quarter slower on AVX2. The results are the same."
        );
    }
}
