// Key files and allow-lists: round trips, modes, and the errors bad files must give.
#include "shared/curve_keys.h"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <zmq.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "shared/rng.h"
#include "shared/textproto.h"

namespace vabs {
namespace {

class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/vabs_curve_keys_XXXXXX";
    VABS_CHECK(mkdtemp(tmpl) != nullptr);
    path_ = tmpl;
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// A fixed, valid key pair (from zmq_curve_keypair) for format tests.
const KeyPair kKeys = {"Yne@$w-vo<fVvi]a<NY6T1ed:M$fCG*[IaLV{hID",
                       "D:)Q[IlAW!ahhC2ac:9*A}h:p?([4%wOTJ%JR%cs"};

std::string RandomBytes(uint64_t seed, size_t n) {
  Rng rng(seed);
  std::string s;
  for (size_t i = 0; i < n; ++i) s.push_back(static_cast<char>(rng.NextU64() & 0xFF));
  return s;
}

TEST(Z85Test, MatchesLibzmqEncoderAndRoundTrips) {
  for (uint64_t seed = 1; seed <= 50; ++seed) {
    const std::string raw = RandomBytes(seed, 32);
    char expected[41];
    ASSERT_NE(zmq_z85_encode(expected, reinterpret_cast<const uint8_t*>(raw.data()), 32), nullptr);
    auto encoded = EncodeZ85Key(raw);
    ASSERT_TRUE(encoded.ok());
    EXPECT_EQ(*encoded, std::string(expected, 40));
    auto decoded = DecodeZ85Key(*encoded);
    ASSERT_TRUE(decoded.ok());
    EXPECT_EQ(*decoded, raw);
  }
}

TEST(Z85Test, RejectsBadKeys) {
  EXPECT_FALSE(IsValidZ85Key(""));
  EXPECT_FALSE(IsValidZ85Key(kKeys.public_key.substr(0, 39)));
  EXPECT_FALSE(IsValidZ85Key(kKeys.public_key + "0"));
  std::string bad = kKeys.public_key;
  bad[7] = '"';  // not in the alphabet
  EXPECT_FALSE(IsValidZ85Key(bad));
  // "#####" is 85^5 - 1, beyond 32 bits.
  EXPECT_FALSE(IsValidZ85Key("#####" + kKeys.public_key.substr(5)));
  EXPECT_TRUE(IsValidZ85Key(kKeys.public_key));
  EXPECT_FALSE(EncodeZ85Key("short").ok());
}

TEST(KeyFileTest, WriteThenLoadRoundTripsWithSecretMode0600) {
  TempDir dir;
  const std::string keys_dir = dir.path() + "/keys";
  ASSERT_TRUE(WriteKeyPair(keys_dir, "worker-0", kKeys, false).ok());
  struct stat st;
  ASSERT_EQ(stat(SecretKeyPath(keys_dir, "worker-0").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  ASSERT_EQ(stat(keys_dir.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0700u);
  auto loaded = LoadKeyPair(keys_dir, "worker-0");
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(loaded->public_key, kKeys.public_key);
  EXPECT_EQ(loaded->secret_key, kKeys.secret_key);

  const Status again = WriteKeyPair(keys_dir, "worker-0", kKeys, false);
  EXPECT_EQ(again.code(), StatusCode::kAlreadyExists);
  EXPECT_TRUE(WriteKeyPair(keys_dir, "worker-0", kKeys, true).ok());
  EXPECT_EQ(WriteKeyPair(keys_dir, "../evil", kKeys, false).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(WriteKeyPair(keys_dir, "w", KeyPair{"nope", kKeys.secret_key}, false).code(),
            StatusCode::kInvalidArgument);
}

TEST(KeyFileTest, MissingFileIsNotFoundNamingThePath) {
  auto r = LoadPublicKey("/nonexistent/dir/coordinator.pub");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("/nonexistent/dir/coordinator.pub"), std::string::npos);
}

TEST(KeyFileTest, BadContentsAreCorruptionWithLocation) {
  const std::string pub_header = kCurvePublicKeyHeader;
  struct Case {
    std::string text;
    std::string expect_in_message;
  };
  const Case cases[] = {
      {"", "missing the header"},
      {kKeys.public_key + "\n", "missing the header"},
      {std::string(kCurveSecretKeyHeader) + "\n" + kKeys.secret_key + "\n", "secret key file"},
      {pub_header + "\n", "no key"},
      {pub_header + "\n# just a comment\n", "no key"},
      {pub_header + "\n" + kKeys.public_key.substr(1) + "\n", "k.pub:2:"},
      {pub_header + "\n" + kKeys.public_key + " trailing\n", "k.pub:2:"},
      {pub_header + "\n" + kKeys.public_key + "\n" + kKeys.secret_key + "\n", "second key"},
  };
  for (const Case& c : cases) {
    auto r = ParseKeyFile(c.text, kCurvePublicKeyHeader, "k.pub");
    ASSERT_FALSE(r.ok()) << c.text;
    EXPECT_EQ(r.status().code(), StatusCode::kCorruption) << c.text;
    EXPECT_NE(r.status().message().find(c.expect_in_message), std::string::npos)
        << r.status().message();
  }
  auto ok = ParseKeyFile(pub_header + "\n\n" + kKeys.public_key + "  # worker-0\n",
                         kCurvePublicKeyHeader, "k.pub");
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(*ok, kKeys.public_key);
}

TEST(AllowListTest, ParsesKeysNamesAndComments) {
  // '#' is a Z85 digit, but one too large to start a 5-digit group: a key can contain it,
  // never start with it, so a line starting with '#' is always a comment.
  const std::string hash_key = kKeys.public_key.substr(0, 2) + "#" + kKeys.public_key.substr(3);
  ASSERT_TRUE(IsValidZ85Key(hash_key));
  EXPECT_FALSE(IsValidZ85Key("#" + kKeys.public_key.substr(1)));
  const std::string text = "# allowed workers\n\n" + kKeys.public_key + "  # worker-0\n" +
                           hash_key + "\n   # indented comment\n";
  auto list = ParseAllowList(text, "allowed");
  ASSERT_TRUE(list.ok()) << list.status().ToString();
  EXPECT_EQ(list->size(), 2u);
  EXPECT_TRUE(list->Contains(kKeys.public_key));
  EXPECT_TRUE(list->Contains(hash_key));
  EXPECT_FALSE(list->Contains(kKeys.secret_key));
  EXPECT_EQ(list->names_by_key.at(kKeys.public_key), "worker-0");
  EXPECT_EQ(list->names_by_key.at(hash_key), "");

  auto empty = ParseAllowList("# nobody yet\n", "allowed");
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(empty->size(), 0u);
}

TEST(AllowListTest, BadLineIsCorruptionWithLineNumber) {
  const std::string text = "# ok\n" + kKeys.public_key + "\nnot-a-key\n";
  auto list = ParseAllowList(text, "allowed_workers");
  ASSERT_FALSE(list.ok());
  EXPECT_EQ(list.status().code(), StatusCode::kCorruption);
  EXPECT_NE(list.status().message().find("allowed_workers:3:"), std::string::npos)
      << list.status().message();
  auto trailing = ParseAllowList(kKeys.public_key + " worker-0\n", "a");
  EXPECT_EQ(trailing.status().code(), StatusCode::kCorruption);
  EXPECT_EQ(LoadAllowList("/nonexistent/allowed").status().code(), StatusCode::kNotFound);
}

TEST(AllowListTest, ConcatenatedPublicKeyFilesAreAnAllowList) {
  TempDir dir;
  const KeyPair other = {"rq:rM>}U?@Lns47E1%kR.o@n%FcmmsL/@{H8]yf7",
                         "JTKVSB%%)wK0E.X)V>+}o?pNmC{O&4W4b!Ni{Lh6"};
  ASSERT_TRUE(WriteKeyPair(dir.path(), "worker-0", kKeys, false).ok());
  ASSERT_TRUE(WriteKeyPair(dir.path(), "worker-1", other, false).ok());
  auto a = ReadFile(PublicKeyPath(dir.path(), "worker-0"));
  auto b = ReadFile(PublicKeyPath(dir.path(), "worker-1"));
  ASSERT_TRUE(a.ok() && b.ok());
  auto list = ParseAllowList(*a + *b, "cat");
  ASSERT_TRUE(list.ok()) << list.status().ToString();
  EXPECT_EQ(list->size(), 2u);
  EXPECT_EQ(list->names_by_key.at(other.public_key), "worker-1");
}

TEST(AllowListTest, AppendCreatesTheFileAndNeverDuplicates) {
  TempDir dir;
  const std::string path = dir.path() + "/allowed_workers";
  ASSERT_TRUE(AppendToAllowList(path, kKeys.public_key, "worker-0").ok());
  ASSERT_TRUE(AppendToAllowList(path, kKeys.public_key, "worker-0").ok());
  auto list = LoadAllowList(path);
  ASSERT_TRUE(list.ok()) << list.status().ToString();
  EXPECT_EQ(list->size(), 1u);
  auto text = ReadFile(path);
  ASSERT_TRUE(text.ok());
  EXPECT_EQ(text->find(kKeys.public_key), text->rfind(kKeys.public_key));
  EXPECT_EQ(AppendToAllowList(path, "bad", "x").code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace vabs
