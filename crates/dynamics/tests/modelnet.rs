//! The ModelNet OFF layout loader on files this test writes.

use membrane_dynamics::off::{ModelNetSplit, load_modelnet};

fn cube(size: f32) -> String {
    let s = size;
    format!(
        "OFF\n8 6 0\n0 0 0\n{s} 0 0\n{s} {s} 0\n0 {s} 0\n0 0 {s}\n{s} 0 {s}\n{s} {s} {s}\n0 {s} {s}\n\
         4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 2 3 7 6\n4 1 2 6 5\n4 0 4 7 3\n"
    )
}

const TETRA: &str = "OFF4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";

#[test]
fn reads_the_layout_it_wrote() {
    let dir = tempfile::tempdir().unwrap();
    for (class, texts) in [
        ("box", vec![cube(1.0), cube(2.0)]),
        ("tetra", vec![TETRA.to_string()]),
    ] {
        for split in ["train", "test"] {
            let d = dir.path().join(class).join(split);
            std::fs::create_dir_all(&d).unwrap();
            for (i, t) in texts.iter().enumerate() {
                std::fs::write(d.join(format!("{class}_{i:04}.off")), t).unwrap();
            }
        }
    }
    let set = load_modelnet(dir.path(), ModelNetSplit::Train, 10, 64, 3).unwrap();
    assert_eq!(set.classes, vec!["box", "tetra"]);
    assert_eq!(set.labels, vec![0, 0, 1]);
    assert!(set.clouds.iter().all(|c| c.len() == 64));
    // Centred and at tool scale.
    for c in &set.clouds {
        let far = c
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
            .fold(0.0, f32::max);
        assert!((0.049..=0.151).contains(&far), "{far}");
    }
    let limited = load_modelnet(dir.path(), ModelNetSplit::Test, 1, 8, 3).unwrap();
    assert_eq!(limited.labels, vec![0, 1]);

    // A broken file is named with its line.
    std::fs::write(
        dir.path().join("tetra/train/tetra_0001.off"),
        "OFF\n4 4 0\n0 0 0\n1 0\n",
    )
    .unwrap();
    let e = load_modelnet(dir.path(), ModelNetSplit::Train, 10, 8, 3)
        .unwrap_err()
        .to_string();
    assert!(e.contains("tetra_0001.off") && e.contains("line 4"), "{e}");
}
