//! A full disk and a read-only output folder during `train`: a clear error naming the file, the
//! last good checkpoint intact, and `--resume` finishing like an uninterrupted run once the
//! fault is gone.
//!
//! Both faults need root on Linux (a size-limited tmpfs; `chattr +i`, since root ignores mode
//! bits). Where that is not available the test says so on stderr and checks nothing.

use halfcar_trainer::train::Checkpoint;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

mod common;
use common::{BIN, SHORT_RUN};

fn train(out: &Path, extra: &[&str]) -> Output {
    Command::new(BIN).args(SHORT_RUN).arg("--out").arg(out).args(extra).stdout(Stdio::null()).output().unwrap()
}

fn resume(out: &Path) -> Output {
    Command::new(BIN)
        .args(["train", "--quiet", "--no-report", "--resume"])
        .arg(out)
        .stdout(Stdio::null())
        .output()
        .unwrap()
}

fn sh(cmd: &str, args: &[&str]) -> bool {
    Command::new(cmd).args(args).stderr(Stdio::null()).status().map(|s| s.success()).unwrap_or(false)
}

/// The champion of an undisturbed run. `tag` keeps the two tests' runs apart: they run in
/// parallel in one process, and a shared folder let one test delete the other's run mid-way.
fn reference(tag: &str) -> Vec<f64> {
    let out = std::env::temp_dir().join(format!("halfcar-disk-ref-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    assert!(train(&out, &[]).status.success());
    let c = Checkpoint::load(&out).unwrap().champion.unwrap();
    let _ = std::fs::remove_dir_all(&out);
    c
}

/// Unmounts on drop.
struct Tmpfs(PathBuf);
impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = sh("umount", &[self.0.to_str().unwrap()]);
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_full_disk_stops_train_with_a_clear_error_and_the_checkpoint_intact() {
    let mnt = std::env::temp_dir().join(format!("halfcar-full-{}", std::process::id()));
    std::fs::create_dir_all(&mnt).unwrap();
    if !sh("mount", &["-t", "tmpfs", "-o", "size=2m", "tmpfs", mnt.to_str().unwrap()]) {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    }
    let _guard = Tmpfs(mnt.clone());
    let champion = reference("full");
    let out = mnt.join("run");
    // the disk fills up once the run has written its first checkpoint
    let child = Command::new(BIN)
        .args(SHORT_RUN)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while !out.join("checkpoint.bin").exists() {
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    let filler = mnt.join("filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).unwrap();
        while f.write_all(&[0u8; 4096]).is_ok() {}
        let _ = f.sync_all();
    }
    let r = child.wait_with_output().unwrap();
    assert!(!r.status.success(), "train succeeded on a full disk");
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("No space left on device") && err.contains("cannot write"), "{err}");
    assert!(err.contains("is unchanged"), "the error says the previous file is kept: {err}");
    let ck = Checkpoint::load(&out).expect("the last good checkpoint loads");
    assert!(!ck.log.is_empty() && ck.champion.is_none(), "stopped mid-run with {} generations", ck.log.len());
    assert!(!out.join(".checkpoint.bin.tmp").exists(), "no half-written temporary file is left");
    // space again: the run resumes and ends as if nothing happened
    std::fs::remove_file(&filler).unwrap();
    let r = resume(&out);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(Checkpoint::load(&out).unwrap().champion, Some(champion));
}

#[test]
fn a_read_only_output_folder_stops_train_with_a_clear_error_and_the_checkpoint_intact() {
    let out = std::env::temp_dir().join(format!("halfcar-ro-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    // a run killed half-way leaves a checkpoint to resume from
    let mut child = Command::new(BIN)
        .args(SHORT_RUN)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    while Checkpoint::load(&out).map(|c| c.log.len() < 5).unwrap_or(true) {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let _ = child.kill();
    let _ = child.wait();
    let before = std::fs::read(out.join("checkpoint.bin")).unwrap();
    if Checkpoint::load(&out).unwrap().champion.is_some() {
        eprintln!("skipped: the run finished before it could be interrupted");
        return;
    }
    if !sh("chattr", &["+i", out.to_str().unwrap()]) {
        eprintln!("skipped: cannot make the folder immutable here (chattr +i needs root)");
        return;
    }
    let r = resume(&out);
    let _ = sh("chattr", &["-i", out.to_str().unwrap()]);
    assert!(!r.status.success(), "train wrote into a read-only folder");
    let err = String::from_utf8_lossy(&r.stderr);
    // resume first rewrites log.csv from the checkpoint, so that is the first write refused:
    // creating its temporary file ("cannot write"), or, when the killed run left that temporary
    // file behind (killed mid-write; an immutable folder still lets an existing file be
    // rewritten), the rename over log.csv ("cannot replace")
    let names_a_file = ["log.csv", "checkpoint.bin"].iter().any(|f| err.contains(&format!("{}/{f}", out.display())));
    let refused = err.contains("cannot write") || err.contains("cannot replace");
    assert!(refused && names_a_file && err.contains("not permitted"), "{err}");
    assert!(err.contains("is unchanged"), "the error says the previous file is kept: {err}");
    assert_eq!(std::fs::read(out.join("checkpoint.bin")).unwrap(), before, "the checkpoint is untouched");
    let r = resume(&out);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(Checkpoint::load(&out).unwrap().champion, Some(reference("read-only")));
    let _ = std::fs::remove_dir_all(&out);
}
