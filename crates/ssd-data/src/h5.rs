//! HDF5 helpers shared by the file layouts: opening with clear errors, typed reads with shape
//! and dtype checks, compressed writes, and atomic replacement of files.

use std::io::Read;
use std::path::{Path, PathBuf};

use hdf5::types::TypeDescriptor;
use ndarray::{Array1, Array2, ArrayView2};

use crate::error::{DataError, Result};

/// gzip level of every dataset we write (h5py's default for `compression="gzip"`).
pub const GZIP_LEVEL: u8 = 4;
/// Rows per chunk of every dataset we write.
pub const CHUNK_ROWS: usize = 65_536;

const HDF5_SIGNATURE: [u8; 8] = [0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n'];

/// Why HDF5 refused to open a file with an HDF5 signature: another process's lock, or damage.
fn open_error(path: &Path, message: String) -> DataError {
    if message.contains("unable to lock file") {
        DataError::Locked { path: path.into(), message }
    } else {
        DataError::Corrupt { path: path.into(), message }
    }
}

pub(crate) fn open(path: &Path) -> Result<hdf5::File> {
    let mut signature = [0u8; 8];
    match std::fs::File::open(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(DataError::NotFound { path: path.into() });
        }
        Err(source) => {
            return Err(DataError::Io { path: path.into(), source });
        }
        Ok(mut f) => {
            // A file shorter than the signature cannot be HDF5 either.
            if f.read_exact(&mut signature).is_err() || signature != HDF5_SIGNATURE {
                return Err(DataError::NotHdf5 { path: path.into() });
            }
        }
    }
    let file = hdf5::File::with_options()
        .with_fapl(|p| p.sec2())
        .open(path)
        .map_err(|e| open_error(path, e.to_string()))?;
    close_on_exec(&file, path)?;
    Ok(file)
}

/// Checks the file's global heap collections (where HDF5 keeps variable-length data, such as
/// our string attributes) before HDF5 reads them. HDF5 1.14's reader loops forever on a
/// collection whose free-space object has size 0, which a run of zeroed bytes produces (found
/// by `tests/fuzz.rs`); this walks each collection's objects by the same rules and calls such
/// a file damaged instead.
pub(crate) fn check_global_heaps(path: &Path) -> Result<()> {
    use std::io::{Seek, SeekFrom};
    let io = |source| DataError::Io { path: path.into(), source };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let mut buf = vec![0u8; 1 << 20];
    let mut pos = 0u64; // the file offset of buf[0]
    loop {
        file.seek(SeekFrom::Start(pos)).map_err(io)?;
        let n = read_up_to(&mut file, &mut buf).map_err(io)?;
        let starts: Vec<u64> = (0..n.saturating_sub(3))
            .filter(|&i| &buf[i..i + 4] == b"GCOL")
            .map(|i| pos + i as u64)
            .collect();
        for start in starts {
            if !collection_advances(&mut file, start).map_err(io)? {
                return Err(DataError::Corrupt {
                    path: path.into(),
                    message: format!(
                        "global heap collection at byte {start} has an object of size 0"
                    ),
                });
            }
        }
        if n < buf.len() {
            return Ok(());
        }
        pos += (n - 3) as u64; // a signature across the boundary is seen in the next block
    }
}

/// Whether the objects of the global heap collection at `start` each move the walk on (false:
/// HDF5's reader would loop forever). Not a collection (a chance "GCOL" in data): true.
fn collection_advances(file: &mut std::fs::File, start: u64) -> std::io::Result<bool> {
    use std::io::{Seek, SeekFrom};
    // "GCOL", version 1, 3 reserved bytes, the collection's size (8 bytes, at least HDF5's
    // minimum of 4096); then objects, each a 16-byte header (index, references, reserved, size)
    // and its data padded to 8 bytes, the free space (index 0) last and unpadded.
    let mut header = [0u8; 16];
    file.seek(SeekFrom::Start(start))?;
    if read_up_to(file, &mut header)? < 16 {
        return Ok(true);
    }
    let size = u64::from_le_bytes(header[8..16].try_into().expect("8 bytes"));
    if header[4] != 1 || !(4096..=1 << 26).contains(&size) {
        return Ok(true);
    }
    let mut body = vec![0u8; size as usize];
    file.seek(SeekFrom::Start(start))?;
    let end = read_up_to(file, &mut body)?;
    let mut p = 16;
    while p + 16 <= end {
        let index = u16::from_le_bytes([body[p], body[p + 1]]);
        let object = u64::from_le_bytes(body[p + 8..p + 16].try_into().expect("8 bytes"));
        let need = if index > 0 { 16 + object.div_ceil(8).saturating_mul(8) } else { object };
        if need == 0 {
            return Ok(false);
        }
        p = p.saturating_add(usize::try_from(need).unwrap_or(usize::MAX));
    }
    Ok(true)
}

/// Reads until `buf` is full or the file ends; the bytes read.
fn read_up_to(file: &mut std::fs::File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// Marks the descriptor of a file HDF5 opened (with the POSIX `sec2` driver) close-on-exec.
///
/// HDF5 opens files without `O_CLOEXEC`. A child process that any thread starts while the file
/// is open inherits the descriptor, and with it the file's lock, which then outlives our
/// `close()`: until the child exits, opening the file again fails with "unable to lock file"
/// (seen in our own tests, whose threads spawn `ssd` while others read files). A child started
/// between HDF5's `open()` and this call still inherits it: the window is narrowed, not closed.
#[cfg(unix)]
fn close_on_exec(file: &hdf5::File, path: &Path) -> Result<()> {
    let mut handle: *mut std::ffi::c_void = std::ptr::null_mut();
    // SAFETY: `file.id()` is a valid open file id for the borrow's lifetime, and the call only
    // writes the driver's handle into `handle`; HDF5's global lock serialises the call.
    let status = hdf5::sync::sync(|| unsafe {
        hdf5_sys::h5f::H5Fget_vfd_handle(file.id(), hdf5_sys::h5p::H5P_DEFAULT, &mut handle)
    });
    if status < 0 || handle.is_null() {
        return Err(DataError::Hdf5 {
            path: path.into(),
            key: "/".into(),
            message: "HDF5 gave no file handle for the open file".into(),
        });
    }
    // SAFETY: the sec2 driver's handle points at its `int` descriptor, alive while the file is.
    let fd = unsafe { *handle.cast::<std::ffi::c_int>() };
    // SAFETY: fcntl on a descriptor we own through `file`; it changes only its flags.
    let set = unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFD);
        flags >= 0 && libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC) >= 0
    };
    if !set {
        return Err(DataError::Io { path: path.into(), source: std::io::Error::last_os_error() });
    }
    Ok(())
}

/// Elsewhere no child inherits descriptors without asking.
#[cfg(not(unix))]
fn close_on_exec(_file: &hdf5::File, _path: &Path) -> Result<()> {
    Ok(())
}

pub(crate) fn hdf5_err(path: &Path, key: &str, e: hdf5::Error) -> DataError {
    DataError::Hdf5 { path: path.into(), key: key.to_string(), message: e.to_string() }
}

pub(crate) fn dataset(
    file: &hdf5::File,
    path: &Path,
    key: &str,
) -> Result<(hdf5::Dataset, TypeDescriptor)> {
    if !link_exists(file, key) {
        return Err(DataError::MissingKey { path: path.into(), key: key.into() });
    }
    let ds = file.dataset(key).map_err(|e| hdf5_err(path, key, e))?;
    let dtype = ds.dtype().and_then(|d| d.to_descriptor()).map_err(|e| hdf5_err(path, key, e))?;
    Ok((ds, dtype))
}

/// `link_exists` on a nested key fails if an intermediate group is missing; check level by level.
pub(crate) fn link_exists(file: &hdf5::File, key: &str) -> bool {
    let mut prefix = String::new();
    for part in key.split('/') {
        if !prefix.is_empty() {
            prefix.push('/');
        }
        prefix.push_str(part);
        if !file.link_exists(&prefix) {
            return false;
        }
    }
    true
}

/// Reads a float dataset of any rank as f32 (f64 is converted), with its shape.
pub(crate) fn read_f32_any(
    file: &hdf5::File,
    path: &Path,
    key: &str,
) -> Result<(Vec<f32>, Vec<usize>)> {
    let (ds, dtype) = dataset(file, path, key)?;
    let flat: Vec<f32> = match dtype {
        TypeDescriptor::Float(hdf5::types::FloatSize::U4) => ds.read_raw::<f32>(),
        TypeDescriptor::Float(_) => {
            ds.read_raw::<f64>().map(|v| v.into_iter().map(|x| x as f32).collect())
        }
        other => {
            return Err(DataError::Dtype {
                path: path.into(),
                key: key.into(),
                expected: "a float type",
                found: other.to_string(),
            });
        }
    }
    .map_err(|e| hdf5_err(path, key, e))?;
    Ok((flat, ds.shape()))
}

/// Reads `[N]` or `[N, k]` floats as `[N, k]` (`k = 1` for 1-D).
pub(crate) fn read_f32_2d(file: &hdf5::File, path: &Path, key: &str) -> Result<Array2<f32>> {
    let (flat, shape) = read_f32_any(file, path, key)?;
    let (n, k) = match shape.as_slice() {
        [n] => (*n, 1),
        [n, k] => (*n, *k),
        _ => {
            return Err(DataError::Shape {
                path: path.into(),
                key: key.into(),
                expected: "[N] or [N, k]".into(),
                found: shape,
            });
        }
    };
    Ok(Array2::from_shape_vec((n, k), flat).expect("HDF5 returned shape-many elements"))
}

pub(crate) fn read_f32_1d(file: &hdf5::File, path: &Path, key: &str) -> Result<Array1<f32>> {
    let arr = read_f32_2d(file, path, key)?;
    if arr.ncols() != 1 {
        return Err(DataError::Shape {
            path: path.into(),
            key: key.into(),
            expected: "[N]".into(),
            found: arr.shape().to_vec(),
        });
    }
    let n = arr.len();
    Ok(arr.into_shape_with_order(n).expect("one column"))
}

pub(crate) fn read_bool_1d(file: &hdf5::File, path: &Path, key: &str) -> Result<Array1<bool>> {
    let (ds, dtype) = dataset(file, path, key)?;
    if ds.ndim() != 1 {
        return Err(DataError::Shape {
            path: path.into(),
            key: key.into(),
            expected: "[N]".into(),
            found: ds.shape(),
        });
    }
    let values: Vec<bool> = match dtype {
        TypeDescriptor::Boolean => ds.read_raw::<bool>(),
        // Some converters write flags as 0/1 integers or floats.
        TypeDescriptor::Unsigned(_) | TypeDescriptor::Integer(_) => {
            ds.read_raw::<i64>().map(|v| v.into_iter().map(|x| x != 0).collect())
        }
        TypeDescriptor::Float(_) => {
            ds.read_raw::<f64>().map(|v| v.into_iter().map(|x| x != 0.0).collect())
        }
        other => {
            return Err(DataError::Dtype {
                path: path.into(),
                key: key.into(),
                expected: "bool",
                found: other.to_string(),
            });
        }
    }
    .map_err(|e| hdf5_err(path, key, e))?;
    Ok(Array1::from(values))
}

pub(crate) fn write_2d(
    file: &hdf5::File,
    path: &Path,
    key: &str,
    arr: ArrayView2<'_, f32>,
) -> Result<()> {
    let rows = arr.nrows().clamp(1, CHUNK_ROWS);
    file.new_dataset_builder()
        .chunk((rows, arr.ncols().max(1)))
        .deflate(GZIP_LEVEL)
        .with_data(arr.as_standard_layout().view())
        .create(key)
        .map(|_| ())
        .map_err(|e| hdf5_err(path, key, e))
}

pub(crate) fn write_1d<T: hdf5::H5Type>(
    file: &hdf5::File,
    path: &Path,
    key: &str,
    arr: &Array1<T>,
) -> Result<()> {
    let rows = arr.len().clamp(1, CHUNK_ROWS);
    file.new_dataset_builder()
        .chunk(rows)
        .deflate(GZIP_LEVEL)
        .with_data(arr.view())
        .create(key)
        .map(|_| ())
        .map_err(|e| hdf5_err(path, key, e))
}

/// Writes a float array of any rank (row-major `data` of `shape`), chunked by rows and gzipped.
pub(crate) fn write_f32_nd(
    file: &hdf5::File,
    path: &Path,
    key: &str,
    data: &[f32],
    shape: &[usize],
) -> Result<()> {
    let view = ndarray::ArrayViewD::from_shape(shape, data).map_err(|e| DataError::Hdf5 {
        path: path.into(),
        key: key.into(),
        message: e.to_string(),
    })?;
    let mut chunk: Vec<usize> = shape.iter().map(|&d| d.max(1)).collect();
    chunk[0] = chunk[0].min(CHUNK_ROWS);
    file.new_dataset_builder()
        .chunk(chunk)
        .deflate(GZIP_LEVEL)
        .with_data(view)
        .create(key)
        .map(|_| ())
        .map_err(|e| hdf5_err(path, key, e))
}

/// Writes a file through `write` to a temporary name in the same folder, then renames it into
/// place: an interrupted or failed write never leaves a partial file at `path`.
pub(crate) fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temp_path(path);
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|source| DataError::Io { path: path.into(), source })
}

/// Creates a file for writing without object timestamps (so equal data gives equal bytes).
pub(crate) fn create(path: &Path) -> Result<hdf5::File> {
    let file = hdf5::File::with_options()
        .with_fcpl(|p| p.obj_track_times(false))
        // Closing the file closes whatever still refers to it, so its lock is gone when the
        // writer returns. With HDF5's default (weak) degree the file stayed open, and locked,
        // until its last object was freed: a read right after a write then failed once in a
        // while with "unable to lock file, errno = 11".
        .with_fapl(|p| p.sec2().fclose_degree(hdf5::file::FileCloseDegree::Strong))
        .create(path)
        .map_err(|e| hdf5_err(path, "/", e))?;
    close_on_exec(&file, path)?;
    Ok(file)
}

/// Writes string attributes on the root group.
pub(crate) fn write_attributes(
    file: &hdf5::File,
    path: &Path,
    attributes: &std::collections::BTreeMap<String, String>,
) -> Result<()> {
    for (name, value) in attributes {
        let value: hdf5::types::VarLenUnicode = value.parse().map_err(|e| DataError::Hdf5 {
            path: path.into(),
            key: format!("@{name}"),
            message: format!("{e}"),
        })?;
        file.new_attr::<hdf5::types::VarLenUnicode>()
            .shape(())
            .create(name.as_str())
            .and_then(|a| a.as_writer().write_scalar(&value))
            .map_err(|e| hdf5_err(path, &format!("@{name}"), e))?;
    }
    Ok(())
}

pub(crate) fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// The descriptors a child process starts with, as the files they point at.
    fn child_descriptors() -> Vec<PathBuf> {
        let out = std::process::Command::new("sh")
            .args(["-c", "for f in /proc/$$/fd/*; do readlink \"$f\" || true; done"])
            .output()
            .unwrap();
        assert!(out.status.success());
        String::from_utf8(out.stdout).unwrap().lines().map(PathBuf::from).collect()
    }

    #[test]
    fn a_child_process_inherits_no_descriptor_of_an_open_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("written.hdf5");
        let written = create(&path).unwrap();
        let real = path.canonicalize().unwrap();
        assert!(!child_descriptors().contains(&real), "the writer's file reached the child");
        written.close().unwrap();
        let read = open(&path).unwrap();
        assert!(!child_descriptors().contains(&real), "the reader's file reached the child");
        drop(read);
        // The parent's own descriptor is there while the file is open (the check can fail).
        let read = open(&path).unwrap();
        let fd_links: Vec<PathBuf> = std::fs::read_dir("/proc/self/fd")
            .unwrap()
            .filter_map(|e| std::fs::read_link(e.unwrap().path()).ok())
            .collect();
        assert!(fd_links.contains(&real));
        drop(read);
    }
}
