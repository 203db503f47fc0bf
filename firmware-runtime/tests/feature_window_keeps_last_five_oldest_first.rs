//! The D3RQN was trained on the last five feature vectors in time order (oldest first); a
//! window that reorders or keeps stale vectors feeds it a sequence it never saw.

use firmware_runtime::control::window::{FeatureWindow, WindowTensor};

#[test]
fn feature_window_keeps_last_five_oldest_first() {
    let mut w = FeatureWindow::new();
    let mut out: WindowTensor = [[-1.0; 256]; 5];
    for i in 0..4 {
        w.push(&[i as f32; 256]);
        assert!(!w.copy_oldest_first(&mut out), "not full after {} pushes", i + 1);
    }
    assert_eq!(out[0][0], -1.0, "untouched while not full");
    for i in 4..12 {
        w.push(&[i as f32; 256]);
        assert!(w.is_full());
        assert!(w.copy_oldest_first(&mut out));
        let firsts: Vec<f32> = out.iter().map(|row| row[0]).collect();
        let want: Vec<f32> = (i - 4..=i).map(|v| v as f32).collect();
        assert_eq!(firsts, want);
        assert!(out.iter().all(|row| row.iter().all(|&v| v == row[0])));
    }
    w.clear();
    assert!(w.is_empty());
}

/// Training fills the window with copies of the first vector (`window_fill` in the policy
/// card); the runtime does the same, so the first decision sees what training's first did.
#[test]
fn first_vector_fills_the_window_as_in_training() {
    let mut w = FeatureWindow::new();
    let mut out: WindowTensor = [[0.0; 256]; 5];
    w.push_padded(&[7.0; 256]);
    assert!(w.copy_oldest_first(&mut out));
    assert!(out.iter().all(|row| row[0] == 7.0));
    w.push_padded(&[8.0; 256]);
    assert!(w.copy_oldest_first(&mut out));
    let firsts: Vec<f32> = out.iter().map(|row| row[0]).collect();
    assert_eq!(firsts, vec![7.0, 7.0, 7.0, 7.0, 8.0]);
}
