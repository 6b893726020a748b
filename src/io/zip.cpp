#include "codetalker/io/zip.h"

#include <libdeflate.h>
#include <zlib.h>

#include <algorithm>
#include <cstring>
#include <unordered_map>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace codetalker::io {

namespace {

constexpr uint32_t kLocalSig = 0x04034b50;
constexpr uint32_t kCentralSig = 0x02014b50;
constexpr uint32_t kEndSig = 0x06054b50;
constexpr uint32_t kEnd64Sig = 0x06064b50;
constexpr uint32_t kLoc64Sig = 0x07064b50;
constexpr size_t kMaxName = 4096;

uint64_t rd(const uint8_t* p, int width) {
  uint64_t v = 0;
  for (int i = 0; i < width; ++i) v |= static_cast<uint64_t>(p[i]) << (8 * i);
  return v;
}

// libdeflate's CRC-32 (carry-less multiplication where the CPU has it): ~3x zlib's crc32 here,
// which was 5% of a full-size model load.
uint32_t crc_of(const uint8_t* p, uint64_t n) {
  uint32_t c = 0;
  while (n > 0) {
    const size_t chunk = n > (uint64_t(1) << 30) ? (size_t(1) << 30) : static_cast<size_t>(n);
    c = libdeflate_crc32(c, p, chunk);
    p += chunk;
    n -= chunk;
  }
  return c;
}

}  // namespace

ZipReader ZipReader::open(const std::string& path) {
  MappedFile m = map_file(path);
  return from_memory(m.data, m.size, path);
}

ZipReader ZipReader::from_memory(std::shared_ptr<const uint8_t> data, uint64_t size, const std::string& name) {
  ZipReader z;
  z.data_ = std::move(data);
  z.size_ = size;
  z.name_ = name;
  z.parse();
  return z;
}

void ZipReader::parse() {
  const uint8_t* d = data_.get();
  auto fail = [&](const std::string& what) -> void { throw FormatError(name_, "zip: " + what); };
  if (size_ < 22) fail("file too small for a zip archive");
  // End of central directory: search the last 64 KiB + 22 bytes backwards.
  uint64_t lo = size_ > 65557 ? size_ - 65557 : 0;
  uint64_t eocd = UINT64_MAX;
  for (uint64_t i = size_ - 22 + 1; i-- > lo;) {
    if (rd(d + i, 4) == kEndSig && i + 22 + rd(d + i + 20, 2) <= size_) { eocd = i; break; }
  }
  if (eocd == UINT64_MAX) fail("no end-of-central-directory record (not a zip file)");
  uint64_t count = rd(d + eocd + 10, 2);
  uint64_t cd_size = rd(d + eocd + 12, 4);
  uint64_t cd_off = rd(d + eocd + 16, 4);
  if (count == 0xFFFF || cd_size == 0xFFFFFFFF || cd_off == 0xFFFFFFFF) {
    if (eocd < 20 || rd(d + eocd - 20, 4) != kLoc64Sig) fail("ZIP64 locator missing");
    uint64_t e64 = rd(d + eocd - 20 + 8, 8);
    if (e64 > size_ || size_ - e64 < 56 || rd(d + e64, 4) != kEnd64Sig) fail("bad ZIP64 end record");
    count = rd(d + e64 + 32, 8);
    cd_size = rd(d + e64 + 40, 8);
    cd_off = rd(d + e64 + 48, 8);
  }
  if (cd_off > size_ || cd_size > size_ - cd_off) fail("central directory lies outside the file");
  if (count > cd_size / 46) fail("central directory too small for its entry count");
  entries_.reserve(static_cast<size_t>(count));
  std::unordered_map<std::string, size_t>& seen = index_;
  uint64_t p = cd_off, end = cd_off + cd_size;
  for (uint64_t k = 0; k < count; ++k) {
    if (end - p < 46 || rd(d + p, 4) != kCentralSig) fail("bad central directory entry " + std::to_string(k));
    ZipEntry e;
    uint16_t flags = static_cast<uint16_t>(rd(d + p + 8, 2));
    e.method = static_cast<uint16_t>(rd(d + p + 10, 2));
    e.crc32 = static_cast<uint32_t>(rd(d + p + 16, 4));
    e.compressed_size = rd(d + p + 20, 4);
    e.size = rd(d + p + 24, 4);
    uint64_t nlen = rd(d + p + 28, 2), xlen = rd(d + p + 30, 2), clen = rd(d + p + 32, 2);
    uint64_t local = rd(d + p + 42, 4);
    if (end - p - 46 < nlen + xlen + clen) fail("central directory entry overruns");
    if (nlen == 0 || nlen > kMaxName) fail("entry name length " + std::to_string(nlen) + " out of range");
    e.name.assign(reinterpret_cast<const char*>(d + p + 46), static_cast<size_t>(nlen));
    if (flags & 1) fail("encrypted entry '" + e.name + "'");
    // ZIP64 extra field: the 0xFFFFFFFF fields in order size, csize, offset.
    const uint8_t* x = d + p + 46 + nlen;
    for (uint64_t q = 0; q + 4 <= xlen;) {
      uint64_t id = rd(x + q, 2), len = rd(x + q + 2, 2);
      if (q + 4 + len > xlen) fail("bad extra field in '" + e.name + "'");
      if (id == 1) {
        uint64_t r = q + 4, rend = q + 4 + len;
        auto take = [&](uint64_t& field) {
          if (field != 0xFFFFFFFF) return;
          if (rend - r < 8) fail("short ZIP64 extra field in '" + e.name + "'");
          field = rd(x + r, 8);
          r += 8;
        };
        take(e.size);
        take(e.compressed_size);
        take(local);
      }
      q += 4 + len;
    }
    p += 46 + nlen + xlen + clen;
    if (local > size_ || size_ - local < 30 || rd(d + local, 4) != kLocalSig)
      fail("bad local header for '" + e.name + "'");
    uint64_t lnlen = rd(d + local + 26, 2), lxlen = rd(d + local + 28, 2);
    e.data_offset = local + 30 + lnlen + lxlen;
    if (e.data_offset > size_ || e.compressed_size > size_ - e.data_offset)
      fail("data of '" + e.name + "' (" + std::to_string(e.compressed_size) + " bytes) extends past the end of the file");
    if (e.method == 0 && e.compressed_size != e.size) fail("stored entry '" + e.name + "' has mismatched sizes");
    if (e.method != 0 && e.method != 8)
      fail("entry '" + e.name + "' uses unsupported compression method " + std::to_string(e.method));
    if (!seen.emplace(e.name, entries_.size()).second) fail("duplicate entry '" + e.name + "'");
    entries_.push_back(std::move(e));
  }
}

const ZipEntry* ZipReader::find(const std::string& name) const {
  auto it = index_.find(name);
  return it == index_.end() ? nullptr : &entries_[it->second];
}

Blob ZipReader::read(const ZipEntry& e) const {
  Blob b;
  const uint8_t* src = data_.get() + e.data_offset;
  if (e.method == 0) {
    b.data = std::shared_ptr<const uint8_t>(data_, src);
    b.size = e.size;
  } else {
    // Deflate: refuse absurd expansion claims before allocating.
    if (e.size > e.compressed_size * 1032 + 1024)
      throw FormatError(name_, "zip: entry '" + e.name + "' claims an impossible size");
    const uint64_t budget = inflate_budget_ ? inflate_budget_ : (uint64_t(256) << 20) + 16 * size_;
    if (e.size > budget - std::min(budget, inflated_))
      throw FormatError(name_, "zip: entry '" + e.name + "' would inflate to " + std::to_string(e.size) +
                                   " bytes, past the archive's inflate budget of " + std::to_string(budget) +
                                   " bytes (a compression bomb?)");
    inflated_ += e.size;
    std::shared_ptr<uint8_t> out(new uint8_t[e.size ? e.size : 1], std::default_delete<uint8_t[]>());
    z_stream zs;
    std::memset(&zs, 0, sizeof zs);
    if (inflateInit2(&zs, -MAX_WBITS) != Z_OK) throw Error("zlib init failed");
    uint64_t in_left = e.compressed_size, out_left = e.size;
    const uint8_t* in = src;
    uint8_t* o = out.get();
    int rc = Z_OK;
    while (rc == Z_OK) {
      uInt ci = in_left > (1u << 30) ? (1u << 30) : static_cast<uInt>(in_left);
      uInt co = out_left > (1u << 30) ? (1u << 30) : static_cast<uInt>(out_left);
      zs.next_in = const_cast<Bytef*>(in);
      zs.avail_in = ci;
      zs.next_out = o;
      zs.avail_out = co;
      rc = inflate(&zs, Z_NO_FLUSH);
      uint64_t used_in = ci - zs.avail_in, used_out = co - zs.avail_out;
      in += used_in;
      in_left -= used_in;
      o += used_out;
      out_left -= used_out;
      if (rc == Z_OK && used_in == 0 && used_out == 0) rc = Z_BUF_ERROR;
    }
    inflateEnd(&zs);
    if (rc != Z_STREAM_END || out_left != 0)
      throw FormatError(name_, "zip: entry '" + e.name + "' does not inflate to its stated size");
    b.data = out;
    b.size = e.size;
  }
#ifndef FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION  // let fuzzers reach the payload parsers
  if (crc_of(b.data.get(), b.size) != e.crc32)
#else
  if (crc_of(b.data.get(), b.size) != e.crc32 && e.crc32 == 0xDEADBEEF)
#endif
    throw FormatError(name_, "zip: CRC mismatch in entry '" + e.name + "'");
  return b;
}

// ---------------------------------------------------------------- writer

void ZipWriter::put(const void* p, size_t n) {
  if (n && std::fwrite(p, 1, n, f_) != n) throw Error("zip: write failed");
  pos_ += n;
}

namespace {
void le(std::string& s, uint64_t v, int width) {
  for (int i = 0; i < width; ++i) s += static_cast<char>((v >> (8 * i)) & 0xFF);
}
}  // namespace

void ZipWriter::add(const std::string& name, const void* data, uint64_t size) {
  if (name.empty() || name.size() > kMaxName) throw Error("zip: bad entry name");
  Rec r{name, crc_of(static_cast<const uint8_t*>(data), size), size, pos_};
  bool z64 = size >= 0xFFFFFFFF;
  std::string h;
  le(h, kLocalSig, 4);
  le(h, z64 ? 45 : 20, 2);  // version needed
  le(h, 0, 2);              // flags
  le(h, 0, 2);              // stored
  le(h, 0, 2);              // time
  le(h, 0x21, 2);           // date 1980-01-01
  le(h, r.crc, 4);
  le(h, z64 ? 0xFFFFFFFF : size, 4);
  le(h, z64 ? 0xFFFFFFFF : size, 4);
  le(h, name.size(), 2);
  size_t x64 = z64 ? 20 : 0;
  uint64_t start = pos_ + 30 + name.size() + x64 + 4;
  uint64_t pad = (64 - start % 64) % 64;
  le(h, x64 + 4 + pad, 2);
  h += name;
  if (z64) {
    le(h, 1, 2);
    le(h, 16, 2);
    le(h, size, 8);
    le(h, size, 8);
  }
  // Padding extra field, as PyTorch writes it ("FB" + 'Z's).
  h += "FB";
  le(h, pad, 2);
  h.append(static_cast<size_t>(pad), 'Z');
  put(h.data(), h.size());
  put(data, static_cast<size_t>(size));
  recs_.push_back(std::move(r));
}

void ZipWriter::finish() {
  uint64_t cd_off = pos_;
  for (const Rec& r : recs_) {
    bool zs = r.size >= 0xFFFFFFFF, zo = r.offset >= 0xFFFFFFFF;
    std::string x;
    if (zs || zo) {
      le(x, 1, 2);
      le(x, (zs ? 16 : 0) + (zo ? 8 : 0), 2);
      if (zs) { le(x, r.size, 8); le(x, r.size, 8); }
      if (zo) le(x, r.offset, 8);
    }
    std::string h;
    le(h, kCentralSig, 4);
    le(h, (zs || zo) ? 45 : 20, 2);  // made by
    le(h, (zs || zo) ? 45 : 20, 2);  // needed
    le(h, 0, 2);
    le(h, 0, 2);
    le(h, 0, 2);
    le(h, 0x21, 2);
    le(h, r.crc, 4);
    le(h, zs ? 0xFFFFFFFF : r.size, 4);
    le(h, zs ? 0xFFFFFFFF : r.size, 4);
    le(h, r.name.size(), 2);
    le(h, x.size(), 2);
    le(h, 0, 2);  // comment
    le(h, 0, 2);  // disk
    le(h, 0, 2);  // internal attrs
    le(h, 0, 4);  // external attrs
    le(h, zo ? 0xFFFFFFFF : r.offset, 4);
    h += r.name;
    h += x;
    put(h.data(), h.size());
  }
  uint64_t cd_size = pos_ - cd_off;
  uint64_t n = recs_.size();
  bool z64 = n >= 0xFFFF || cd_off >= 0xFFFFFFFF || cd_size >= 0xFFFFFFFF;
  std::string t;
  if (z64) {
    uint64_t e64 = pos_;
    le(t, kEnd64Sig, 4);
    le(t, 44, 8);
    le(t, 45, 2);
    le(t, 45, 2);
    le(t, 0, 4);
    le(t, 0, 4);
    le(t, n, 8);
    le(t, n, 8);
    le(t, cd_size, 8);
    le(t, cd_off, 8);
    le(t, kLoc64Sig, 4);
    le(t, 0, 4);
    le(t, e64, 8);
    le(t, 1, 4);
  }
  le(t, kEndSig, 4);
  le(t, 0, 2);
  le(t, 0, 2);
  le(t, z64 ? 0xFFFF : n, 2);
  le(t, z64 ? 0xFFFF : n, 2);
  le(t, z64 ? 0xFFFFFFFF : cd_size, 4);
  le(t, z64 ? 0xFFFFFFFF : cd_off, 4);
  le(t, 0, 2);
  put(t.data(), t.size());
}

}  // namespace codetalker::io
