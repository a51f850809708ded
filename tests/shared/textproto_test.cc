// Study specs parse, and bad ones fail with file:line:col and the field named.
#include "shared/textproto.h"

#include <gtest/gtest.h>

#include "shared/proto/study.pb.h"

namespace vabs {
namespace {

TEST(TextProto, ParsesTheDesignSketch) {
  proto::StudySpec spec;
  const std::string text = R"(
    name: "quick"
    seed: 2020
    collect { town: "Town01" weathers: [1, 3, 6, 8] control_frames: 20000 }
    densities: [EMPTY, REGULAR, DENSE]
    training_seeds: [1, 2, 3]
    variant { name: "priv6" privileged { classes: SIX } }
  )";
  ASSERT_TRUE(ParseTextProto(text, "quick.textproto", &spec).ok());
  EXPECT_EQ(spec.seed(), 2020u);
  EXPECT_EQ(spec.densities_size(), 3);
  EXPECT_EQ(spec.variant(0).privileged().classes(), proto::SIX);
}

TEST(TextProto, UnknownFieldNamesLineColumnAndSuggestion) {
  proto::StudySpec spec;
  const Status s = ParseTextProto("name: \"x\"\n  training_seedz: [1]\n", "bad.textproto", &spec);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("bad.textproto:2:3"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("training_seedz"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("did you mean \"training_seeds\""), std::string::npos)
      << s.message();
}

TEST(TextProto, BadEnumValueIsAnError) {
  proto::StudySpec spec;
  const Status s = ParseTextProto("densities: [EMPTY, CROWDED]\n", "d.textproto", &spec);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("d.textproto:1:"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("CROWDED"), std::string::npos) << s.message();
}

TEST(TextProto, MissingFileIsNotFound) {
  proto::StudySpec spec;
  const Status s = LoadTextProto("/nonexistent/study.textproto", &spec);
  EXPECT_EQ(s.code(), StatusCode::kNotFound);
  EXPECT_NE(s.message().find("/nonexistent/study.textproto"), std::string::npos);
}

}  // namespace
}  // namespace vabs
