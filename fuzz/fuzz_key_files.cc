// libFuzzer: CURVE key files and the allow-list (files an operator or a Secret provides).
// Any input: no crash; whatever parses is a valid Z85 key that round-trips through raw bytes.
#include <cstddef>
#include <cstdint>
#include <string>

#include "shared/curve_keys.h"

namespace {

void CheckKey(const std::string& key) {
  VABS_CHECK(vabs::IsValidZ85Key(key));
  auto raw = vabs::DecodeZ85Key(key);
  VABS_CHECK(raw.ok() && raw->size() == 32);
  auto back = vabs::EncodeZ85Key(*raw);
  VABS_CHECK(back.ok() && *back == key);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  for (const char* header : {vabs::kCurvePublicKeyHeader, vabs::kCurveSecretKeyHeader}) {
    auto key = vabs::ParseKeyFile(text, header, "fuzz.key");
    if (key.ok()) {
      CheckKey(*key);
    } else {
      VABS_CHECK(key.status().code() == vabs::StatusCode::kCorruption);
    }
  }
  auto list = vabs::ParseAllowList(text, "fuzz.allow");
  if (list.ok()) {
    for (const auto& [key, name] : list->names_by_key) CheckKey(key);
  } else {
    VABS_CHECK(list.status().code() == vabs::StatusCode::kCorruption);
  }
  // Raw bytes straight into the Z85 decoder, and 32 of them through the encoder.
  auto raw = vabs::DecodeZ85Key(text);
  if (raw.ok()) CheckKey(text);
  if (size == 32) CheckKey(*vabs::EncodeZ85Key(text));
  return 0;
}
