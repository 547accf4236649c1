//! One-call lz4 frame compression and decompression between whole buffers (liblz4's frame API,
//! through the `lz4` crate's bindings).
//!
//! The streaming `lz4::Encoder` / `lz4::Decoder` go through their own intermediate buffers (and
//! `read_to_end` hands the decoder small windows), which costs a copy of every chunk. Here the
//! compressor writes straight into a buffer of `LZ4F_compressBound` capacity, and the
//! decompressor straight into a buffer of the declared size, which is also a hard limit on the
//! output (a corrupt frame cannot make it allocate more).
//!
//! Frames written: independent blocks of up to 4 MiB, content size in the header, no content or
//! block checksum (MCAP chunks carry a CRC-32 of the uncompressed records). Any lz4 frame is
//! read (linked blocks, checksums, which liblz4 then verifies).

use lz4::liblz4::{
    BlockChecksum, BlockMode, BlockSize, ContentChecksum, FrameType, LZ4F_VERSION,
    LZ4F_compressBegin, LZ4F_compressBound, LZ4F_compressEnd, LZ4F_compressUpdate,
    LZ4F_createCompressionContext, LZ4F_createDecompressionContext, LZ4F_decompress,
    LZ4F_freeCompressionContext, LZ4F_freeDecompressionContext, LZ4F_getErrorName, LZ4F_isError,
    LZ4FCompressionContext, LZ4FDecompressionContext, LZ4FFrameInfo, LZ4FPreferences,
};
use std::ffi::CStr;

/// Largest frame header (magic, descriptor with content size, header checksum).
const HEADER_MAX: usize = 19;

fn check(code: usize) -> Result<usize, String> {
    // SAFETY: LZ4F_isError / LZ4F_getErrorName accept any value and return a pointer to a
    // static NUL-terminated string.
    unsafe {
        if LZ4F_isError(code) != 0 {
            let name = CStr::from_ptr(LZ4F_getErrorName(code));
            return Err(format!("lz4: {}", name.to_string_lossy()));
        }
    }
    Ok(code)
}

struct CCtx(LZ4FCompressionContext);
impl Drop for CCtx {
    fn drop(&mut self) {
        // SAFETY: created by LZ4F_createCompressionContext, freed once.
        unsafe {
            LZ4F_freeCompressionContext(self.0);
        }
    }
}

struct DCtx(LZ4FDecompressionContext);
impl Drop for DCtx {
    fn drop(&mut self) {
        // SAFETY: created by LZ4F_createDecompressionContext, freed once.
        unsafe {
            LZ4F_freeDecompressionContext(self.0);
        }
    }
}

/// Compress `src` as one lz4 frame into `out` (cleared first). `level` 0 is lz4's fast mode.
pub fn compress(src: &[u8], level: u32, out: &mut Vec<u8>) -> Result<(), String> {
    let prefs = LZ4FPreferences {
        frame_info: LZ4FFrameInfo {
            block_size_id: BlockSize::Max4MB,
            block_mode: BlockMode::Independent,
            content_checksum_flag: ContentChecksum::NoChecksum,
            frame_type: FrameType::Frame,
            content_size: src.len() as u64,
            dict_id: 0,
            block_checksum_flag: BlockChecksum::NoBlockChecksum,
        },
        compression_level: level,
        auto_flush: 1,
        favor_dec_speed: 0,
        reserved: [0; 3],
    };
    let mut ctx = CCtx(LZ4FCompressionContext(std::ptr::null_mut()));
    // SAFETY: every call gets a live context, and a destination pointer with the number of
    // writable bytes behind it (the spare capacity of `out`, at least `LZ4F_compressBound` +
    // header, which liblz4 guarantees is enough); `set_len` covers only bytes it wrote.
    unsafe {
        check(LZ4F_createCompressionContext(&mut ctx.0, LZ4F_VERSION))?;
        let bound = check(LZ4F_compressBound(src.len(), &prefs))? + HEADER_MAX;
        out.clear();
        out.reserve(bound);
        let cap = out.capacity();
        let dst = out.as_mut_ptr();
        let mut n = check(LZ4F_compressBegin(ctx.0, dst, cap, &prefs))?;
        n += check(LZ4F_compressUpdate(
            ctx.0,
            dst.add(n),
            cap - n,
            src.as_ptr(),
            src.len(),
            std::ptr::null(),
        ))?;
        n += check(LZ4F_compressEnd(
            ctx.0,
            dst.add(n),
            cap - n,
            std::ptr::null(),
        ))?;
        out.set_len(n);
    }
    Ok(())
}

/// Decompress the lz4 frame at the start of `src` into `out` (cleared first), producing at most
/// `limit` bytes. Returns an error for a corrupt frame, a frame cut short, or one that holds more
/// than `limit` bytes; bytes after the frame are ignored.
pub fn decompress(src: &[u8], limit: usize, out: &mut Vec<u8>) -> Result<(), String> {
    let mut ctx = DCtx(LZ4FDecompressionContext(std::ptr::null_mut()));
    out.clear();
    out.reserve(limit);
    let (mut read, mut written) = (0usize, 0usize);
    // SAFETY: a live context; the source range is inside `src`, the destination range inside
    // the spare capacity of `out` (`limit - written` bytes from `written`); liblz4 reports how
    // many bytes it read and wrote, and `set_len` covers only those written.
    unsafe {
        check(LZ4F_createDecompressionContext(&mut ctx.0, LZ4F_VERSION))?;
        let dst = out.as_mut_ptr();
        loop {
            let mut dst_len = limit - written;
            let mut src_len = src.len() - read;
            let hint = check(LZ4F_decompress(
                ctx.0,
                dst.add(written),
                &mut dst_len,
                src.as_ptr().add(read),
                &mut src_len,
                std::ptr::null(),
            ))?;
            read += src_len;
            written += dst_len;
            out.set_len(written);
            if hint == 0 {
                return Ok(());
            }
            if src_len == 0 && dst_len == 0 {
                return Err(if written == limit {
                    format!("lz4: frame holds more than the declared {limit} bytes")
                } else {
                    format!("lz4: frame cut short after {read} of {} bytes", src.len())
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(n: usize) -> Vec<u8> {
        // Half compressible text, half pseudo-random bytes.
        let mut x = 12345u32;
        (0..n)
            .map(|i| {
                if i % 1000 < 500 {
                    b"ftq lz4 frame "[i % 14]
                } else {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                    (x >> 16) as u8
                }
            })
            .collect()
    }

    #[test]
    fn round_trip_sizes_and_levels() {
        for n in [0, 1, 100, 70_000, 5 << 20] {
            let src = sample(n);
            for level in [0, 1, 9] {
                let mut packed = Vec::new();
                compress(&src, level, &mut packed).unwrap();
                let mut back = Vec::new();
                decompress(&packed, n, &mut back).unwrap();
                assert!(back == src, "n {n} level {level}");
            }
        }
    }

    #[test]
    fn reads_frames_of_the_streaming_encoder_with_checksums() {
        use std::io::Write;
        let src = sample(300_000);
        let mut enc = lz4::EncoderBuilder::new()
            .checksum(ContentChecksum::ChecksumEnabled)
            .block_mode(BlockMode::Linked)
            .build(Vec::new())
            .unwrap();
        enc.write_all(&src).unwrap();
        let (packed, r) = enc.finish();
        r.unwrap();
        let mut back = Vec::new();
        decompress(&packed, src.len(), &mut back).unwrap();
        assert!(back == src);
        // A flipped byte in the data: the content checksum (or the block decoder) catches it.
        let mut bad = packed.clone();
        let mid = bad.len() / 2;
        bad[mid] ^= 0xFF;
        assert!(decompress(&bad, src.len(), &mut back).is_err());
    }

    #[test]
    fn short_limit_cut_and_garbage_are_errors() {
        let src = sample(100_000);
        let mut packed = Vec::new();
        compress(&src, 0, &mut packed).unwrap();
        let mut out = Vec::new();
        let e = decompress(&packed, src.len() - 1, &mut out).unwrap_err();
        assert!(e.contains("more than"), "{e}");
        assert!(out.len() < src.len());
        let e = decompress(&packed[..packed.len() / 2], src.len(), &mut out).unwrap_err();
        assert!(e.contains("cut short"), "{e}");
        assert!(decompress(b"not an lz4 frame at all", 100, &mut out).is_err());
        assert!(decompress(b"", 100, &mut out).is_err());
    }
}
