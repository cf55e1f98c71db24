//! Fingerprints of what a stage reads and writes, so that a re-run redoes only what changed.
//!
//! A fingerprint is SHA-256 over length-prefixed fields. Small files (settings, labels, sparse
//! models up to [`CONTENT_LIMIT`]) count by content; large files (images, dense maps, outputs)
//! by path, size and modification time, which is what changes when a program rewrites them and
//! costs one `stat` each.
use sha2::{Digest, Sha256};
use std::path::Path;
use std::time::UNIX_EPOCH;

/// Files up to this size are fingerprinted by content in [`Fingerprint::tree_content`].
pub const CONTENT_LIMIT: u64 = 16 << 20;

/// Folders deeper than this are not followed (a guard against symbolic-link cycles).
const MAX_DEPTH: usize = 32;

pub struct Fingerprint {
    hash: Sha256,
}

impl Fingerprint {
    /// A fingerprint of `kind` (so that equal fields of different things differ).
    pub fn new(kind: &str) -> Fingerprint {
        let mut f = Fingerprint { hash: Sha256::new() };
        f.bytes(b"planeforge-batch-1");
        f.str(kind);
        f
    }

    fn bytes(&mut self, b: &[u8]) {
        self.hash.update((b.len() as u64).to_le_bytes());
        self.hash.update(b);
    }

    pub fn str(&mut self, s: &str) -> &mut Fingerprint {
        self.bytes(s.as_bytes());
        self
    }

    /// A named value, as JSON.
    pub fn value<T: serde::Serialize>(&mut self, name: &str, v: &T) -> &mut Fingerprint {
        self.str(name);
        let json = serde_json::to_string(v).unwrap_or_default();
        self.str(&json)
    }

    /// A file's content (or that it is missing).
    pub fn file(&mut self, name: &str, path: &Path) -> &mut Fingerprint {
        self.str(name);
        match std::fs::read(path) {
            Ok(bytes) => {
                self.str("file");
                self.bytes(&bytes);
            }
            Err(_) => {
                self.str("absent");
            }
        }
        self
    }

    /// Every file under `dir`: path and content, or path, size and time when larger than
    /// [`CONTENT_LIMIT`]. A file may also be given for `dir`.
    pub fn tree_content(&mut self, name: &str, dir: &Path) -> &mut Fingerprint {
        self.tree(name, dir, true)
    }

    /// Every file under `dir`: path, size and modification time.
    pub fn tree_stat(&mut self, name: &str, dir: &Path) -> &mut Fingerprint {
        self.tree(name, dir, false)
    }

    fn tree(&mut self, name: &str, dir: &Path, content: bool) -> &mut Fingerprint {
        self.str(name);
        match std::fs::metadata(dir) {
            Err(_) => {
                self.str("absent");
            }
            Ok(m) if m.is_file() => {
                self.str("single");
                self.entry("", dir, &m, content);
            }
            Ok(_) => {
                self.str("tree");
                self.walk(dir, "", content, 0);
            }
        }
        self
    }

    fn walk(&mut self, dir: &Path, rel: &str, content: bool, depth: usize) {
        if depth > MAX_DEPTH {
            self.str("too deep");
            return;
        }
        let mut names: Vec<_> = match std::fs::read_dir(dir) {
            Ok(d) => d.filter_map(|e| e.ok()).map(|e| e.file_name()).collect(),
            Err(_) => {
                self.str("unreadable");
                return;
            }
        };
        names.sort();
        for n in names {
            let path = dir.join(&n);
            let child = if rel.is_empty() {
                n.to_string_lossy().into_owned()
            } else {
                format!("{rel}/{}", n.to_string_lossy())
            };
            match std::fs::metadata(&path) {
                Ok(m) if m.is_dir() => {
                    self.str("dir");
                    self.str(&child);
                    self.walk(&path, &child, content, depth + 1);
                }
                Ok(m) => self.entry(&child, &path, &m, content),
                Err(_) => {
                    self.str("dangling");
                    self.str(&child);
                }
            }
        }
    }

    fn entry(&mut self, rel: &str, path: &Path, m: &std::fs::Metadata, content: bool) {
        self.str(rel);
        if content && m.len() <= CONTENT_LIMIT {
            match std::fs::read(path) {
                Ok(bytes) => {
                    self.str("content");
                    self.bytes(&bytes);
                    return;
                }
                Err(_) => {
                    self.str("unreadable");
                    return;
                }
            }
        }
        let mtime = m.modified().ok().and_then(|t| t.duration_since(UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos());
        self.str("stat");
        self.hash.update(m.len().to_le_bytes());
        self.hash.update(mtime.to_le_bytes());
    }

    /// The fingerprint as 64 hex digits.
    pub fn finish(&mut self) -> String {
        let digest = std::mem::take(&mut self.hash).finalize();
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn of(dir: &Path, content: bool) -> String {
        let mut f = Fingerprint::new("t");
        if content {
            f.tree_content("d", dir);
        } else {
            f.tree_stat("d", dir);
        }
        f.finish()
    }

    #[test]
    fn content_and_stat_fingerprints_see_the_changes_they_should() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir_all(d.join("sub")).unwrap();
        std::fs::write(d.join("a.txt"), b"one").unwrap();
        std::fs::write(d.join("sub/b.txt"), b"two").unwrap();
        let (c0, s0) = (of(d, true), of(d, false));
        assert_eq!(c0, of(d, true), "deterministic");
        assert_ne!(c0, s0, "content and stat differ");

        // Same content written again: content unchanged, the time changed.
        std::thread::sleep(std::time::Duration::from_millis(20));
        std::fs::write(d.join("a.txt"), b"one").unwrap();
        assert_eq!(of(d, true), c0);
        assert_ne!(of(d, false), s0);

        std::fs::write(d.join("sub/b.txt"), b"TWO").unwrap();
        assert_ne!(of(d, true), c0);

        let before = of(d, true);
        std::fs::rename(d.join("sub/b.txt"), d.join("sub/c.txt")).unwrap();
        assert_ne!(of(d, true), before, "a renamed file changes it");

        assert_eq!(of(&d.join("missing"), true), of(&d.join("other-missing"), true));
        assert_ne!(of(&d.join("missing"), true), of(d, true));
    }

    #[test]
    fn fields_are_length_prefixed() {
        let a = Fingerprint::new("t").str("ab").str("c").finish();
        let b = Fingerprint::new("t").str("a").str("bc").finish();
        assert_ne!(a, b);
        assert_eq!(a.len(), 64);
    }
}
