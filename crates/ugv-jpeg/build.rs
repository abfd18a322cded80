//! Links libjpeg-turbo's TurboJPEG API when pkg-config finds it (Debian: libturbojpeg0-dev);
//! otherwise encoding falls back to the pure-Rust jpeg-encoder and DCT-scaled decoding is
//! unavailable, so a fresh machine still builds. Which library was used is recorded in every
//! output whose bytes depend on it (simulate.json, a dataset's manifest).

fn main() {
    println!("cargo:rustc-check-cfg=cfg(turbojpeg)");
    println!("cargo:rerun-if-env-changed=UGVDATA_NO_TURBOJPEG");
    if std::env::var_os("UGVDATA_NO_TURBOJPEG").is_some() {
        println!("cargo:rustc-env=UGV_JPEG_ENCODER=jpeg-encoder 0.6 (pure Rust)");
        println!("cargo:rustc-env=UGV_TURBOJPEG=");
        return;
    }
    match pkg_config::Config::new()
        .atleast_version("2.0")
        .probe("libturbojpeg")
    {
        Ok(lib) => {
            println!("cargo:rustc-cfg=turbojpeg");
            println!(
                "cargo:rustc-env=UGV_JPEG_ENCODER=libjpeg-turbo {}",
                lib.version
            );
            println!(
                "cargo:rustc-env=UGV_TURBOJPEG=libjpeg-turbo {}",
                lib.version
            );
        }
        Err(e) => {
            watch_pkg_config_dirs();
            println!("cargo:warning=libjpeg-turbo not found ({e}); the simulator's camera uses the slower pure-Rust JPEG encoder and build-dataset cannot decode JPEGs at reduced scale. Install libturbojpeg0-dev for both.");
            println!("cargo:rustc-env=UGV_JPEG_ENCODER=jpeg-encoder 0.6 (pure Rust)");
            println!("cargo:rustc-env=UGV_TURBOJPEG=");
        }
    }
}

/// Reruns this script when a `.pc` file appears in pkg-config's search path, so installing
/// libturbojpeg0-dev after a first build takes effect on the next `cargo build` rather than
/// only after `cargo clean`.
fn watch_pkg_config_dirs() {
    let builtin = std::process::Command::new("pkg-config")
        .args(["--variable", "pc_path", "pkg-config"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let extra = std::env::var("PKG_CONFIG_PATH").unwrap_or_default();
    for dir in builtin.split(':').chain(extra.split(':')) {
        if !dir.is_empty() && std::path::Path::new(dir).is_dir() {
            println!("cargo:rerun-if-changed={dir}");
        }
    }
}
