//! Links libjpeg-turbo's TurboJPEG API when pkg-config finds it (Debian: libturbojpeg0-dev);
//! otherwise the camera falls back to the pure-Rust jpeg-encoder, so a fresh machine still
//! builds. Which encoder was used is recorded in every simulate.json.

fn main() {
    println!("cargo:rustc-check-cfg=cfg(turbojpeg)");
    println!("cargo:rerun-if-env-changed=UGVDATA_NO_TURBOJPEG");
    if std::env::var_os("UGVDATA_NO_TURBOJPEG").is_some() {
        println!("cargo:rustc-env=UGV_JPEG_ENCODER=jpeg-encoder 0.6 (pure Rust)");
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
        }
        Err(e) => {
            println!("cargo:warning=libjpeg-turbo not found ({e}); the simulator's camera uses the slower pure-Rust JPEG encoder. Install libturbojpeg0-dev for 4x faster simulation.");
            println!("cargo:rustc-env=UGV_JPEG_ENCODER=jpeg-encoder 0.6 (pure Rust)");
        }
    }
}
