//! The committed tool URDFs and meshes are exactly what `examples/generate_assets.rs` writes.

#[allow(dead_code)]
#[path = "../examples/generate_assets.rs"]
mod generate_assets;

#[test]
fn committed_assets_match_the_generator() {
    let assets = membrane_scene::assets_dir();
    let files = generate_assets::generate().unwrap();
    assert!(files.len() >= 30);
    for (rel, bytes) in &files {
        let on_disk =
            std::fs::read(assets.join(rel)).unwrap_or_else(|e| panic!("{}: {e}", rel.display()));
        assert!(
            &on_disk == bytes,
            "{} differs from the generator: run `cargo run -p membrane-scene --example \
             generate_assets`",
            rel.display()
        );
    }
    // Every shipped tool and mesh comes from the generator (no stale files).
    for sub in ["urdf/tools", "urdf/augment", "meshes"] {
        for e in std::fs::read_dir(assets.join(sub)).unwrap() {
            let rel = std::path::Path::new(sub).join(e.unwrap().file_name());
            assert!(
                files.iter().any(|(r, _)| *r == rel),
                "{} is not generated",
                rel.display()
            );
        }
    }
}

#[test]
fn generator_writes_a_loadable_tree() {
    let dir = tempfile::tempdir().unwrap();
    let n = generate_assets::write_all(dir.path()).unwrap();
    assert!(n >= 30);
    let c =
        membrane_scene::Catalogue::load(&dir.path().join("urdf/tools"), dir.path(), 32, 1).unwrap();
    assert_eq!(c.tools().len(), 16);
}
