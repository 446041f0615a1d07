//! The sections of a finished MCAP file, read without decoding a chunk: the magic at both ends,
//! the footer, the data-end record and both CRCs ([`Sections`]), the summary section and a
//! metadata record.

use super::codec::{u32_at, u64_at};
use super::error::RecordingError;
use std::path::Path;

/// The MCAP magic, at both ends of a file.
pub(super) const MAGIC: &[u8] = &[0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];
/// Footer record: opcode, length, summary start, summary offset start, summary CRC.
const FOOTER_RECORD: usize = 1 + 8 + 8 + 8 + 4;
/// Data end record: opcode, length, data section CRC.
const DATA_END_RECORD: usize = 1 + 8 + 4;
const OP_FOOTER: u8 = 0x02;
const OP_DATA_END: u8 = 0x0F;

/// `n` bytes of `file` from `offset`.
pub(super) fn read_at(file: &mut std::fs::File, offset: u64, n: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Read as _, Seek as _};
    file.seek(std::io::SeekFrom::Start(offset))?;
    let mut out = Vec::new();
    file.take(n).read_to_end(&mut out)?;
    if (out.len() as u64) < n {
        return Err(std::io::Error::new(
            std::io::ErrorKind::UnexpectedEof,
            format!("{} bytes at byte {offset}, expected {n}", out.len()),
        ));
    }
    Ok(out)
}

/// Where the sections of a finished MCAP file are, read from its footer and data-end record.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sections {
    /// The data section's length: the offset of the data-end record.
    pub(super) data_end: u64,
    /// The data section's CRC as the file states it (0: none).
    pub(super) data_crc: u32,
}

impl Sections {
    /// Opens a finished MCAP file and [`Sections::locate`]s its sections: the file, its length
    /// and where they are.
    pub(super) fn open(path: &Path) -> Result<(std::fs::File, u64, Self), RecordingError> {
        let bad =
            |e: std::io::Error| RecordingError::new(path, format!("cannot read the file: {e}"));
        let mut file = std::fs::File::open(path).map_err(bad)?;
        let len = file.metadata().map_err(bad)?.len();
        let sections = Self::locate(&mut file, len, path)?;
        Ok((file, len, sections))
    }

    /// Checks the magic at both ends, the footer, the data-end record and the summary section's
    /// CRC (the summary is small beside the data), and says where the sections are.
    pub(super) fn locate(
        file: &mut std::fs::File,
        len: u64,
        path: &Path,
    ) -> Result<Self, RecordingError> {
        let bad = |what: String| RecordingError::new(path, what);
        let at = |file: &mut std::fs::File, offset: u64, n: u64| {
            read_at(file, offset, n).map_err(|e| bad(format!("cannot read the file: {e}")))
        };
        let head = at(file, 0, len.min(MAGIC.len() as u64))?;
        if !head.starts_with(MAGIC) {
            return Err(bad(if head.len() < MAGIC.len() {
                format!("truncated: {len} bytes, not even the MCAP magic")
            } else {
                "not an MCAP file (no MCAP magic at the start)".to_owned()
            }));
        }
        let tail_len = (MAGIC.len() + FOOTER_RECORD) as u64;
        let tail_at = len.saturating_sub(tail_len);
        let tail = if len >= (2 * MAGIC.len() + FOOTER_RECORD) as u64 {
            at(file, tail_at, tail_len)?
        } else {
            Vec::new()
        };
        if tail.is_empty() || !tail.ends_with(MAGIC) || tail[0] != OP_FOOTER {
            return Err(bad(format!(
                "truncated: {len} bytes and no MCAP footer and end magic at the end (the file was cut \
                 short or its writer never finished)"
            )));
        }
        let footer = &tail[9..tail.len() - MAGIC.len()];
        let summary_start = u64_at(footer, 0);
        let summary_crc = u32_at(footer, 16);
        if summary_start < (MAGIC.len() + DATA_END_RECORD) as u64 || summary_start > tail_at {
            return Err(bad(format!(
                "corrupt: the footer's summary offset {summary_start} is outside the file (expected a recording with a summary section)"
            )));
        }
        let data_end = summary_start - DATA_END_RECORD as u64;
        let data_end_record = at(file, data_end, DATA_END_RECORD as u64)?;
        if data_end_record[0] != OP_DATA_END {
            return Err(bad(format!(
                "corrupt: no data-end record before the summary at byte {summary_start}"
            )));
        }
        if summary_crc != 0 {
            // The summary section and the footer: a few records per chunk.
            let summary_bytes = at(file, summary_start, len - summary_start)?;
            let found = crc32fast::hash(&summary_bytes[..summary_bytes.len() - MAGIC.len() - 4]);
            if found != summary_crc {
                return Err(bad(format!(
                    "corrupt: summary section CRC is {found:08x}, the file says {summary_crc:08x}"
                )));
            }
        }
        Ok(Self {
            data_end,
            data_crc: u32_at(&data_end_record, 9),
        })
    }

    /// Reads the whole data section, checks its CRC (when the file states one), and hands every
    /// block read to `each` with its offset on the way (the splice copies them).
    pub(super) fn read_data<F>(
        &self,
        file: &mut std::fs::File,
        path: &Path,
        mut each: F,
    ) -> Result<(), RecordingError>
    where
        F: FnMut(u64, &[u8]) -> Result<(), RecordingError>,
    {
        use std::io::{Read as _, Seek as _};
        let bad =
            |e: std::io::Error| RecordingError::new(path, format!("cannot read the file: {e}"));
        file.rewind().map_err(bad)?;
        let mut crc = crc32fast::Hasher::new();
        let mut left = file.take(self.data_end);
        let mut block = vec![0u8; 1 << 20];
        let mut at = 0u64;
        loop {
            let got = left.read(&mut block).map_err(bad)?;
            if got == 0 {
                break;
            }
            crc.update(&block[..got]);
            each(at, &block[..got])?;
            at += got as u64;
        }
        if at != self.data_end {
            return Err(RecordingError::new(
                path,
                format!(
                    "cannot read the file: {at} bytes of a data section of {}",
                    self.data_end
                ),
            ));
        }
        let found = crc.finalize();
        if self.data_crc != 0 && found != self.data_crc {
            return Err(RecordingError::new(
                path,
                format!(
                    "corrupt: data section CRC is {found:08x}, the file says {:08x} (damaged bytes in the first {})",
                    self.data_crc, self.data_end
                ),
            ));
        }
        Ok(())
    }

    /// Checks the data section's CRC, when the file states one ([`Sections::read_data`]).
    pub(super) fn check_data_crc(
        &self,
        file: &mut std::fs::File,
        path: &Path,
    ) -> Result<(), RecordingError> {
        if self.data_crc == 0 {
            return Ok(());
        }
        self.read_data(file, path, |_, _| Ok(()))
    }
}

/// The summary section of an MCAP file of `len` bytes, read with seeks (not the whole file).
pub(super) fn read_summary(
    file: &mut std::fs::File,
    len: u64,
) -> mcap::McapResult<Option<mcap::Summary>> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read as _, Seek as _};
    let mut reader =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(len));
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(need) => {
                let got = file.read(reader.insert(need))?;
                reader.notify_read(got);
            }
            SummaryReadEvent::SeekRequest(to) => {
                reader.notify_seeked(file.seek(to)?);
            }
        }
    }
    Ok(reader.finish())
}

/// The metadata record `index` points at, in an MCAP file of `len` bytes.
pub(super) fn read_metadata(
    file: &mut std::fs::File,
    len: u64,
    index: &mcap::records::MetadataIndex,
) -> mcap::McapResult<mcap::records::Metadata> {
    if index
        .offset
        .checked_add(index.length)
        .is_none_or(|end| end > len)
    {
        return Err(mcap::McapError::BadIndex);
    }
    let record = read_at(file, index.offset, index.length)?;
    let local = mcap::records::MetadataIndex {
        offset: 0,
        ..index.clone()
    };
    mcap::read::metadata(&record, &local)
}
