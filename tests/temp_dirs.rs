//! The tests' scratch folders (tests/common) go away with their test, also
//! when it fails.

mod common;

use std::path::PathBuf;

#[test]
fn a_scratch_folder_is_removed_even_when_its_test_panics() {
    let unwound = std::panic::catch_unwind(|| {
        let dir = common::TempDir::new("panics");
        std::fs::write(dir.join("half-written"), b"x").unwrap();
        std::panic::resume_unwind(Box::new(dir.to_path_buf()));
    });
    let path = *unwound.unwrap_err().downcast::<PathBuf>().unwrap();
    assert!(
        path.starts_with(std::env::temp_dir()) && !path.exists(),
        "{path:?}"
    );
    let a = common::TempDir::unmade("twice");
    let b = common::TempDir::unmade("twice");
    assert_ne!(a.path(), b.path(), "two calls, two folders");
    assert!(!a.exists());
}
