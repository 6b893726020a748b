#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cmath>
#include <cstring>
#include <filesystem>

#include "codetalker/io/array.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "test_support.h"

using namespace codetalker::io;

TEST(Array, HalfRoundTripsEveryFiniteValue) {
  for (uint32_t h = 0; h < 0x10000; ++h) {
    if (((h >> 10) & 0x1f) == 0x1f) continue;  // inf / nan
    float f = half_to_float(static_cast<uint16_t>(h));
    ASSERT_EQ(float_to_half(f), h) << "half bits " << h;
  }
  EXPECT_EQ(half_to_float(0x3c00), 1.0f);
  EXPECT_EQ(half_to_float(0xc000), -2.0f);
  EXPECT_EQ(half_to_float(0x0001), std::ldexp(1.0f, -24));
  EXPECT_EQ(float_to_half(65520.0f), 0x7c00);  // rounds to inf
  EXPECT_EQ(float_to_half(1.0f + std::ldexp(1.0f, -11)), 0x3c00);  // tie to even
}

TEST(Array, BFloat16RoundsToNearestEven) {
  EXPECT_EQ(float_to_bfloat16(1.0f), 0x3f80);
  EXPECT_EQ(bfloat16_to_float(0x3f80), 1.0f);
  EXPECT_EQ(bfloat16_to_float(float_to_bfloat16(3.140625f)), 3.140625f);
}

TEST(Array, StridedViewBecomesContiguousInLogicalOrder) {
  Array a = Array::from_doubles({0, 1, 2, 3, 4, 5}, {2, 3}, DType::F32);
  Array t = a;  // transpose view: shape (3,2), strides (1,3)
  t.shape = {3, 2};
  t.strides = {1, 3};
  EXPECT_FALSE(t.is_contiguous());
  EXPECT_EQ(t.to_doubles(), (std::vector<double>{0, 3, 1, 4, 2, 5}));
  EXPECT_EQ(t.shape_str(), "(3, 2)");
  Array i = t.astype(DType::I64);
  EXPECT_EQ(i.ptr<int64_t>()[5], 5);
}

TEST(AtomicWrite, FailedWriteLeavesOldFileAndNoTemporary) {
  std::string dir = codetalker::test::temp_dir("atomic");
  std::string path = dir + "/out.bin";
  write_file_atomic(path, "old", 3);
  EXPECT_THROW(write_file_atomic(path, [](std::FILE* f) {
                 std::fputs("partial", f);
                 throw codetalker::Error("interrupted");
               }),
               codetalker::Error);
  auto bytes = read_file(path);
  EXPECT_EQ(std::string(bytes.begin(), bytes.end()), "old");
  int files = 0;
  for (auto& e : std::filesystem::directory_iterator(dir)) { (void)e; ++files; }
  EXPECT_EQ(files, 1);
}

TEST(AtomicWrite, TemporaryIsUniqueAndFinalFileHasNormalPermissions) {
  namespace fs = std::filesystem;
  std::string dir = codetalker::test::temp_dir("atomic_perm");
  std::string path = dir + "/out.bin";
  // A file planted under an old-style predictable temporary name is never touched.
  const std::string planted = path + ".tmp";
  write_file_atomic(planted, "planted", 7);
  std::string seen_tmp;
  write_file_atomic(path, [&](std::FILE*) {
    for (auto& e : fs::directory_iterator(dir))
      if (e.path().string() != planted && e.path().filename().string().rfind("out.bin.tmp.", 0) == 0)
        seen_tmp = e.path().string();
  });
  EXPECT_FALSE(seen_tmp.empty()) << "the temporary lives beside the target while it is written";
  EXPECT_FALSE(fs::exists(seen_tmp));
  auto bytes = read_file(planted);
  EXPECT_EQ(std::string(bytes.begin(), bytes.end()), "planted");
  const mode_t mask = ::umask(0);
  ::umask(mask);
  const auto perms = static_cast<unsigned>(fs::status(path).permissions());
  EXPECT_EQ(perms & 0777u, 0666u & ~static_cast<unsigned>(mask)) << "not mkstemp's 0600";
}

TEST(AtomicWrite, RefusesPathsWithNulBytesAndMissingFolders) {
  std::string dir = codetalker::test::temp_dir("atomic_bad");
  EXPECT_THROW(write_file_atomic(dir + std::string("/a\0b", 4), "x", 1), codetalker::Error);
  try {
    write_file_atomic(dir + "/no/such/folder/out.bin", "x", 1);
    FAIL() << "expected an error";
  } catch (const codetalker::Error& e) {
    EXPECT_NE(std::string(e.what()).find("no/such/folder/out.bin"), std::string::npos) << e.what();
  }
}
