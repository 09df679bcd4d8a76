//! Tells the tests whether the CPU that builds them has AVX2 and FMA (`cfg(build_cpu_avx2)`)
//! and AVX-512 F (`cfg(build_cpu_avx512)`), so that a test of the four- or eight-lane kernels
//! shows as ignored, with the reason, on a CPU without it:
//! Rust's test harness cannot skip a test once it runs. Tests are built on the machine that
//! runs them; a target directory moved to a machine of another CPU keeps the answer of the
//! first (the tests still check the CPU they run on before any AVX2 instruction, and pass
//! without comparing anything there). Only a native x86-64 build asks the CPU.

fn main() {
    println!("cargo::rustc-check-cfg=cfg(build_cpu_avx2)");
    println!("cargo::rustc-check-cfg=cfg(build_cpu_avx512)");
    println!("cargo::rerun-if-changed=build.rs");
    let native = std::env::var("HOST").ok() == std::env::var("TARGET").ok();
    let x86_64 = std::env::var("CARGO_CFG_TARGET_ARCH").is_ok_and(|a| a == "x86_64");
    if native && x86_64 && cpu_has_avx2_fma() {
        println!("cargo::rustc-cfg=build_cpu_avx2");
    }
    if native && x86_64 && cpu_has_avx512() {
        println!("cargo::rustc-cfg=build_cpu_avx512");
    }
}

#[cfg(target_arch = "x86_64")]
fn cpu_has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_has_avx2_fma() -> bool {
    false
}

#[cfg(target_arch = "x86_64")]
fn cpu_has_avx512() -> bool {
    cpu_has_avx2_fma() && std::arch::is_x86_feature_detected!("avx512f")
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_has_avx512() -> bool {
    false
}
