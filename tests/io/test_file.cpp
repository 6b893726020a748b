// io::release_mapped_pages: pages of a private file mapping leave the process's resident
// memory and read back as the file's bytes; memory that is not such a mapping is never touched.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "codetalker/io/file.h"
#include "test_support.h"

using namespace codetalker;

namespace {

// This process's resident memory (VmRSS), bytes.
uint64_t resident_bytes() {
  std::ifstream statm("/proc/self/statm");
  uint64_t size = 0, resident = 0;
  statm >> size >> resident;
  return resident * uint64_t(sysconf(_SC_PAGESIZE));
}

}  // namespace

TEST(MappedPages, ReleasedPagesLeaveResidentMemoryAndReadBackAsTheFile) {
  const std::string path = test::temp_dir("mapped_pages") + "/data.bin";
  constexpr size_t kBytes = size_t(64) << 20;
  std::vector<uint8_t> bytes(kBytes);
  for (size_t i = 0; i < kBytes; ++i) bytes[i] = static_cast<uint8_t>(i * 2654435761u >> 13);
  io::write_file_atomic(path, bytes.data(), bytes.size());

  const io::MappedFile m = io::map_file(path, /*copy_on_write=*/true);
  ASSERT_EQ(m.size, kBytes);
  uint64_t sum = 0;
  for (size_t i = 0; i < kBytes; i += 4096) sum += m.data.get()[i];  // every page resident
  const uint64_t before = resident_bytes();
  // An unaligned range inside the mapping: the whole pages within it go.
  io::release_mapped_pages(m.data.get() + 100, kBytes - 200);
  const uint64_t after = resident_bytes();
  EXPECT_GT(before - after, uint64_t(60) << 20) << "resident " << before << " -> " << after;
  EXPECT_EQ(std::memcmp(m.data.get(), bytes.data(), kBytes), 0);  // mapped again from the file
  EXPECT_GT(sum, 0u);
}

TEST(MappedPages, MemoryOutsideAPrivateMappingIsLeftAlone) {
  // Heap memory: releasing it would zero it.
  std::vector<uint8_t> heap(size_t(8) << 20, 7);
  io::release_mapped_pages(heap.data(), heap.size());
  for (size_t i = 0; i < heap.size(); i += 997) ASSERT_EQ(heap[i], 7) << i;

  // A read-only mapping is not a private copy-on-write one, and a range running past the end
  // of a private mapping is not inside it: neither is released (their bytes stay readable).
  const std::string path = test::temp_dir("mapped_pages_ro") + "/data.bin";
  std::vector<uint8_t> bytes(size_t(1) << 20, 3);
  io::write_file_atomic(path, bytes.data(), bytes.size());
  const io::MappedFile ro = io::map_file(path);
  io::release_mapped_pages(ro.data.get(), ro.size);
  EXPECT_EQ(ro.data.get()[12345], 3);
  io::MappedFile cow = io::map_file(path, /*copy_on_write=*/true);
  auto* w = const_cast<uint8_t*>(cow.data.get());
  w[8192] = 9;  // a private copy: a release would revert it to the file's 3
  io::release_mapped_pages(cow.data.get(), cow.size + 4096);
  EXPECT_EQ(cow.data.get()[8192], 9);
}

TEST(MappedPages, WrittenPagesInsideTheRangeKeepTheirBytes) {
  // Weights changed in place after loading (training, an edited state dict) are copy-on-write
  // copies: a release over them gives back only the untouched pages around them.
  const std::string path = test::temp_dir("mapped_pages_written") + "/data.bin";
  constexpr size_t kBytes = size_t(32) << 20, kPage = 4096;
  std::vector<uint8_t> bytes(kBytes, 5);
  io::write_file_atomic(path, bytes.data(), bytes.size());
  io::MappedFile m = io::map_file(path, /*copy_on_write=*/true);
  auto* w = const_cast<uint8_t*>(m.data.get());
  const std::vector<size_t> written = {0, 3 * kPage + 17, (size_t(5) << 20) + 1, kBytes - 1};
  for (size_t at : written) w[at] = 11;
  uint64_t sum = 0;
  for (size_t i = 0; i < kBytes; i += kPage) sum += m.data.get()[i];
  const uint64_t before = resident_bytes();
  io::release_mapped_pages(m.data.get(), kBytes);
  const uint64_t after = resident_bytes();
  for (size_t at : written) EXPECT_EQ(m.data.get()[at], 11) << at;
  EXPECT_EQ(m.data.get()[kPage], 5);  // an untouched page reads back as the file
  EXPECT_GT(before - after, uint64_t(28) << 20) << "resident " << before << " -> " << after;
  EXPECT_GT(sum, 0u);
}
