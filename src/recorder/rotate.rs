//! A recording file that rotates by size.
//!
//! Once the current file would grow past `max_bytes`, it is closed and
//! renamed `FILE.1` (an older `FILE.1` becomes `FILE.2`, and so on up to
//! `keep_files`; the oldest is deleted) and a new `FILE` starts with the
//! recording's header line. So every file is a valid recording on its own
//! (header first), and no line is ever split or lost: the line that did not
//! fit opens the new file, right after the header.
//!
//! The first line written is the header, by the recorder's contract
//! (`recorder::format`: the `header` line comes first).

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// How a recording rotates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rotation {
    /// `None`: never.
    pub(crate) max_bytes: Option<u64>,
    /// Rotated files kept beside the current one.
    pub(crate) keep_files: u32,
}

impl Rotation {
    #[cfg(test)]
    pub(crate) const NEVER: Rotation = Rotation {
        max_bytes: None,
        keep_files: 0,
    };

    /// Whether a line of `line_len` bytes must open a new file, the current
    /// one holding `written` bytes of which `header_len` are its header. A
    /// file never holds only its header: a line longer than `max_bytes`
    /// still goes in (alone), rather than rotating forever.
    pub(crate) fn needs_new_file(&self, written: u64, header_len: u64, line_len: u64) -> bool {
        match self.max_bytes {
            Some(max) => written > header_len && written + line_len > max,
            None => false,
        }
    }
}

/// The recording on disk.
pub(crate) struct RotatingFile {
    path: PathBuf,
    rotation: Rotation,
    out: BufWriter<File>,
    written: u64,
    header: Option<String>,
    rotations: u64,
}

impl RotatingFile {
    /// Creates `path`. A recording already there (the run before a restart)
    /// is rotated away first, as if it had filled up, when rotation keeps
    /// files; otherwise it is truncated.
    pub(crate) fn create(path: &Path, rotation: Rotation) -> io::Result<RotatingFile> {
        let existing = std::fs::metadata(path).map_or(0, |m| m.len());
        if existing > 0 && rotation.max_bytes.is_some() && rotation.keep_files > 0 {
            shift_old_files(path, rotation.keep_files)?;
        }
        Ok(RotatingFile {
            path: path.to_path_buf(),
            rotation,
            out: BufWriter::new(File::create(path)?),
            written: 0,
            header: None,
            rotations: 0,
        })
    }

    /// Takes effect from the next line (a configuration reload).
    pub(crate) fn set_rotation(&mut self, rotation: Rotation) {
        self.rotation = rotation;
    }

    /// Files started after the first.
    pub(crate) fn rotations(&self) -> u64 {
        self.rotations
    }

    /// Writes one whole line (newline included).
    pub(crate) fn write_line(&mut self, line: &str) -> io::Result<()> {
        let len = line.len() as u64;
        match &self.header {
            None => self.header = Some(line.to_string()),
            Some(header) => {
                if self
                    .rotation
                    .needs_new_file(self.written, header.len() as u64, len)
                {
                    self.rotate()?;
                }
            }
        }
        self.out.write_all(line.as_bytes())?;
        self.written += len;
        Ok(())
    }

    pub(crate) fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    #[cfg(test)]
    fn numbered(&self, n: u32) -> PathBuf {
        numbered(&self.path, n)
    }

    fn rotate(&mut self) -> io::Result<()> {
        self.out.flush()?;
        shift_old_files(&self.path, self.rotation.keep_files)?;
        self.out = BufWriter::new(File::create(&self.path)?);
        self.rotations += 1;
        self.written = 0;
        if let Some(header) = &self.header {
            self.out.write_all(header.as_bytes())?;
            self.written = header.len() as u64;
        }
        Ok(())
    }
}

/// `FILE.n`.
fn numbered(path: &Path, n: u32) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(format!(".{n}"));
    PathBuf::from(name)
}

/// FILE becomes FILE.1, FILE.1 becomes FILE.2, ...; the oldest goes (FILE
/// itself when no file is kept).
fn shift_old_files(path: &Path, keep: u32) -> io::Result<()> {
    if keep == 0 {
        return std::fs::remove_file(path);
    }
    let oldest = numbered(path, keep);
    if oldest.exists() {
        std::fs::remove_file(&oldest)?;
    }
    for n in (1..keep).rev() {
        let from = numbered(path, n);
        if from.exists() {
            std::fs::rename(&from, numbered(path, n + 1))?;
        }
    }
    std::fs::rename(path, numbered(path, 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines_of(path: &Path) -> Vec<String> {
        std::fs::read_to_string(path)
            .unwrap_or_default()
            .lines()
            .map(str::to_string)
            .collect()
    }

    #[test]
    fn every_file_starts_with_the_header_and_no_line_is_lost() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.jsonl");
        let rotation = Rotation {
            max_bytes: Some(100),
            keep_files: 100,
        };
        let mut file = RotatingFile::create(&path, rotation).unwrap();
        file.write_line("HEADER\n").unwrap();
        let written: Vec<String> = (0..50).map(|i| format!("line {i:02} ..........")).collect();
        for line in &written {
            file.write_line(&format!("{line}\n")).unwrap();
        }
        file.flush().unwrap();
        let rotations = file.rotations();
        assert!(rotations >= 5, "{rotations}");
        // Oldest first: FILE.n .. FILE.1, then FILE.
        let mut files: Vec<PathBuf> = (1..=rotations as u32)
            .rev()
            .map(|n| file.numbered(n))
            .collect();
        files.push(path.clone());
        let mut read = Vec::new();
        for f in &files {
            let lines = lines_of(f);
            assert_eq!(lines.first().map(String::as_str), Some("HEADER"), "{f:?}");
            let size = std::fs::metadata(f).unwrap().len();
            assert!(size <= 100, "{f:?} has {size} bytes");
            read.extend(lines.into_iter().skip(1));
        }
        assert_eq!(read, written);
    }

    #[test]
    fn only_keep_files_rotated_files_remain() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        let rotation = Rotation {
            max_bytes: Some(30),
            keep_files: 2,
        };
        let mut file = RotatingFile::create(&path, rotation).unwrap();
        file.write_line("H\n").unwrap();
        for i in 0..20 {
            file.write_line(&format!("line number {i:02}\n")).unwrap();
        }
        file.flush().unwrap();
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["r.jsonl", "r.jsonl.1", "r.jsonl.2"]);
        // The newest lines are in FILE, the ones before in FILE.1.
        assert_eq!(lines_of(&path), ["H", "line number 19"]);
        assert_eq!(lines_of(&file.numbered(1)), ["H", "line number 18"]);
    }

    #[test]
    fn the_recording_of_the_run_before_a_restart_is_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        std::fs::write(&path, "OLD HEADER\nold line\n").unwrap();
        let rotation = Rotation {
            max_bytes: Some(1000),
            keep_files: 2,
        };
        let mut file = RotatingFile::create(&path, rotation).unwrap();
        file.write_line("NEW\n").unwrap();
        file.flush().unwrap();
        assert_eq!(lines_of(&path), ["NEW"]);
        assert_eq!(lines_of(&file.numbered(1)), ["OLD HEADER", "old line"]);
        // Without rotation the file is simply replaced.
        let mut plain = RotatingFile::create(&path, Rotation::NEVER).unwrap();
        plain.write_line("ONLY\n").unwrap();
        plain.flush().unwrap();
        assert_eq!(lines_of(&path), ["ONLY"]);
    }

    #[test]
    fn a_line_longer_than_the_limit_gets_a_file_of_its_own() {
        let rotation = Rotation {
            max_bytes: Some(10),
            keep_files: 1,
        };
        // Only the header: the long line goes in rather than rotating again.
        assert!(!rotation.needs_new_file(4, 4, 50));
        assert!(rotation.needs_new_file(8, 4, 50));
        assert!(!rotation.needs_new_file(8, 4, 2));
        assert!(!Rotation::NEVER.needs_new_file(1 << 40, 4, 50));
    }
}
