// A small zip reader/writer for PyTorch checkpoints: stored and deflated
// entries (read), stored 64-byte-aligned entries (write), ZIP64, CRC checks.
#pragma once

#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

namespace codetalker::io {

struct ZipEntry {
  std::string name;
  uint16_t method = 0;         // 0 stored, 8 deflate
  uint32_t crc32 = 0;
  uint64_t compressed_size = 0;
  uint64_t size = 0;           // uncompressed
  uint64_t data_offset = 0;    // of the (compressed) data in the archive
};

// Bytes of one entry: a view into the archive (stored) or a fresh buffer.
struct Blob {
  std::shared_ptr<const uint8_t> data;
  uint64_t size = 0;
};

class ZipReader {
 public:
  // Memory-maps `path`.
  static ZipReader open(const std::string& path);
  // Reads an archive held in memory; `name` labels errors. `data` must stay valid.
  static ZipReader from_memory(std::shared_ptr<const uint8_t> data, uint64_t size, const std::string& name);

  const std::vector<ZipEntry>& entries() const { return entries_; }
  const ZipEntry* find(const std::string& name) const;
  // The entry's bytes (CRC-checked). Stored entries share the archive buffer. Deflated
  // entries are inflated only while the reader's total stays within the inflate budget
  // (default 256 MiB + 16 x the archive's size), checked against the stated size first.
  Blob read(const ZipEntry& e) const;
  void set_inflate_budget(uint64_t bytes) { inflate_budget_ = bytes; }
  const std::string& name() const { return name_; }

 private:
  void parse();
  std::shared_ptr<const uint8_t> data_;
  uint64_t size_ = 0;
  std::string name_;
  std::vector<ZipEntry> entries_;
  std::unordered_map<std::string, size_t> index_;
  uint64_t inflate_budget_ = 0;  // 0: the default above
  mutable uint64_t inflated_ = 0;
};

// Writes stored entries with data aligned to 64 bytes (as torch.save does).
class ZipWriter {
 public:
  explicit ZipWriter(std::FILE* f) : f_(f) {}
  void add(const std::string& name, const void* data, uint64_t size);
  void finish();  // central directory (+ ZIP64 records when needed)

 private:
  void put(const void* p, size_t n);
  struct Rec {
    std::string name;
    uint32_t crc;
    uint64_t size, offset;
  };
  std::FILE* f_;
  uint64_t pos_ = 0;
  std::vector<Rec> recs_;
};

}  // namespace codetalker::io
