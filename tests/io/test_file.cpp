// io::release_mapped_pages: pages of a private file mapping leave the process's resident
// memory and read back as the file's bytes; memory that is not such a mapping is never touched.
// io::OutputSet: a command's outputs appear together on commit, or not at all.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "codetalker/io/error.h"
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

// ---------------------------------------------------------------- OutputSet

namespace {

std::vector<std::string> entries(const std::string& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir, ec))
    out.push_back(std::filesystem::relative(e.path(), dir).string());
  std::sort(out.begin(), out.end());
  return out;
}

void write_text_file(const std::string& path, const std::string& text) { io::write_file_atomic(path, text.data(), text.size()); }

std::string read_text(const std::string& path) {
  const std::vector<uint8_t> b = io::read_file(path);
  return std::string(b.begin(), b.end());
}

}  // namespace

TEST(OutputSet, OutputsAppearTogetherOnCommit) {
  const std::string dir = test::temp_dir("outset_commit");
  write_text_file(dir + "/a.npy", "old");
  std::filesystem::create_directories(dir + "/frames");
  write_text_file(dir + "/frames/keep.txt", "kept");
  {
    io::OutputSet out;
    const std::string a = out.stage(dir + "/a.npy"), glb = out.stage(dir + "/sub/deeper/a.glb");
    const std::string frames = out.stage(dir + "/frames/");
    EXPECT_EQ(std::filesystem::path(a).filename(), "a.npy");
    EXPECT_EQ(std::filesystem::path(frames).filename(), "frames");
    write_text_file(a, "new");
    write_text_file(glb, "glb");
    write_text_file(std::filesystem::path(glb).replace_extension(".wav").string(), "wav");  // written beside it
    std::filesystem::create_directories(frames);
    write_text_file(frames + "/f0.png", "png");
    // Nothing is in place before the commit.
    EXPECT_FALSE(std::filesystem::exists(dir + "/sub/deeper/a.glb"));
    EXPECT_FALSE(std::filesystem::exists(dir + "/frames/f0.png"));
    EXPECT_EQ(read_text(dir + "/a.npy"), "old");
    out.commit();
  }
  EXPECT_EQ(entries(dir), (std::vector<std::string>{"a.npy", "frames", "frames/f0.png", "frames/keep.txt", "sub",
                                                    "sub/deeper", "sub/deeper/a.glb", "sub/deeper/a.wav"}));
  EXPECT_EQ(read_text(dir + "/a.npy"), "new");
}

TEST(OutputSet, WithoutCommitNothingIsLeft) {
  const std::string dir = test::temp_dir("outset_fail");
  write_text_file(dir + "/a.npy", "old");
  try {
    io::OutputSet out;
    write_text_file(out.stage(dir + "/a.npy"), "new");
    const std::string v = out.stage(dir + "/study/videos");
    std::filesystem::create_directories(v);
    write_text_file(v + "/x.mp4", "mp4");
    throw Error("a later output failed");
  } catch (const Error&) {
  }
  EXPECT_EQ(entries(dir), std::vector<std::string>{"a.npy"});  // no staging folder, no study/
  EXPECT_EQ(read_text(dir + "/a.npy"), "old");
  // A path that cannot be made fails at stage(), naming it, and leaves nothing.
  {
    io::OutputSet out;
    write_text_file(out.stage(dir + "/b.npy"), "b");
    try {
      out.stage("/proc/nope/x.mp4");
      ADD_FAILURE() << "staged under /proc";
    } catch (const FormatError& e) {
      EXPECT_NE(std::string(e.what()).find("/proc/nope/x.mp4"), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(entries(dir), std::vector<std::string>{"a.npy"});
  write_text_file(dir + "/file", "x");
  io::OutputSet out;
  EXPECT_THROW(out.stage(dir + "/file/under-a-file.npy"), FormatError);
}
