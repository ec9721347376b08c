// `handeyectl import` on malformed files (refused naming the file, the key or line, and the
// problem), on bad command lines, and what a failed import leaves in DIR: nothing changed.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <random>
#include <set>
#include <sstream>
#include <sys/wait.h>

#include "handeye/cli/import.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"
#include "import_fixtures.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

using namespace handeye;
using namespace handeye::cli::importer;
namespace fs = std::filesystem;
using Plan = core::SyntheticSceneOptions::Plan;

namespace {

struct Outcome {
  int status;
  std::string out, err;
};

Outcome import_file(cli::SampleFormat format, const fs::path& src, const fs::path& dir, int rows = 10, int cols = 10) {
  cli::ImportArgs a;
  a.format = format;
  a.source = src;
  a.directory = dir;
  a.mask_type = "dot_grid";
  a.rows = rows;
  a.cols = cols;
  a.pitch_m = 0.02;
  a.focal_length_px = 1200;
  a.image_size_px = std::make_pair(1280, 1024);
  a.detector = cli::default_image_detector();
  std::ostringstream out, err;
  const int st = cli::run_import(a, out, err);
  return {st, out.str(), err.str()};
}

void write(const fs::path& f, const std::string& text) { std::ofstream(f, std::ios::binary) << text; }

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// Every entry below DIR with its size: what "nothing changed" compares.
std::set<std::string> listing(const fs::path& dir) {
  std::set<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    out.insert(fs::relative(e.path(), dir).string() + (e.is_regular_file() ? ":" + std::to_string(e.file_size()) : "/"));
  }
  return out;
}

struct Case {
  const char* name;
  cli::SampleFormat format;
  const char* file;
  std::string text;
  std::vector<const char*> expected;  // parts of the message
};

}  // namespace

TEST(ImportErrors, MalformedFilesAreRefusedNamingFileKeyAndProblem) {
  const fs::path src = fixtures::fresh_dir("bad_src");
  const char* R = "[[1,0,0],[0,1,0],[0,0,1]]";
  write(src / "a.png", "");  // the csv cases name it; only its existence is checked before the error
  const std::vector<Case> cases = {
      {"missing translation", cli::SampleFormat::kOpenCv, "a.json", "{\"R_gripper2base\": [[0.1, 0.2, 0.3]], \"images\": [\"x.png\"]}",
       {"a.json", "t_gripper2base", "missing"}},
      {"lengths differ", cli::SampleFormat::kOpenCv, "b.json",
       "{\"R_gripper2base\": [[0,0,0],[0,0,0]], \"t_gripper2base\": [[0,0,0],[0,0,0]], \"image_points\": [[1,2]]}",
       {"b.json", "image_points", "1 entries, the robot poses 2"}},
      {"not a rotation", cli::SampleFormat::kOpenCv, "c.json",
       "{\"R_gripper2base\": [" + std::string(R) + ", [[1,0,0],[0,1,0],[0,0.5,1]]], \"t_gripper2base\": [[0,0,0],[0,0,0]], "
       "\"images\": [\"a.png\", \"a.png\"]}",
       {"c.json", "R_gripper2base[1]", "not a rotation matrix"}},
      {"points count", cli::SampleFormat::kOpenCv, "d.json",
       "{\"R_gripper2base\": [[0,0,0]], \"t_gripper2base\": [[0,0,0]], \"image_points\": [[[1,2],[3,4]]]}",
       {"d.json", "image_points[0]", "10 x 10 = 100 points"}},
      {"missing image", cli::SampleFormat::kOpenCv, "e.json",
       "{\"R_gripper2base\": [[0,0,0]], \"t_gripper2base\": [[0,0,0]], \"images\": [\"nowhere.png\"]}",
       {"e.json", "images[0]", "nowhere.png does not exist"}},
      {"yaml syntax", cli::SampleFormat::kOpenCv, "f.yaml", "samples:\n  - robot_pose: [1, 2, 3, 4, 5, 6]\n    points: [1, 2\n",
       {"f.yaml", "line", "not valid YAML"}},
      {"not json", cli::SampleFormat::kOpenCv, "g.json", "{\"R_gripper2base\": [1, 2,", {"g.json", "not valid JSON"}},
      {"easy_handeye2 key", cli::SampleFormat::kEasyHandeye2, "h.samples",
       "samples:\n- robot:\n    translation: {x: 0, y: 0, z: 0}\n    rotation: {x: 0, y: 0, z: 0}\n  tracking:\n"
       "    translation: {x: 0, y: 0, z: 1}\n    rotation: {x: 0, y: 0, z: 0, w: 1}\n",
       {"h.samples", "samples[0].robot.rotation.w", "line 4", "missing"}},
      {"easy_handeye2 quaternion", cli::SampleFormat::kEasyHandeye2, "i.samples",
       "samples:\n- robot:\n    translation: {x: 0, y: 0, z: 0}\n    rotation: {x: 0, y: 0, z: 0, w: 2}\n  tracking:\n"
       "    translation: {x: 0, y: 0, z: 1}\n    rotation: {x: 0, y: 0, z: 0, w: 1}\n",
       {"i.samples", "samples[0].robot", "not a unit quaternion"}},
      {"moveit count", cli::SampleFormat::kMoveIt, "j.yaml",
       "- effector_wrt_world: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0]\n  object_wrt_sensor: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1, 0, 0, 0, 1]\n",
       {"j.yaml", "[0].effector_wrt_world", "line 1", "expected 16 numbers"}},
      {"moveit not homogeneous", cli::SampleFormat::kMoveIt, "k.yaml",
       "- effector_wrt_world: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 2, 1]\n  object_wrt_sensor: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1, 0, 0, 0, 1]\n",
       {"k.yaml", "[0].effector_wrt_world", "last row must be 0 0 0 1"}},
      {"csv number", cli::SampleFormat::kCsv, "l.csv", "1,2,3,0,0,0,a.png\n1,2,x,0,0,0,a.png\n", {"l.csv", "line 2, column 3", "expected a number"}},
      {"csv columns", cli::SampleFormat::kCsv, "m.csv", "1,2,3,0,0\n", {"m.csv", "line 1", "6, 7 or 12 columns"}},
  };
  for (const Case& c : cases) {
    write(src / c.file, c.text);
    const Outcome r = import_file(c.format, src / c.file, fixtures::fresh_dir("bad_out"));
    EXPECT_EQ(r.status, cli::kExitDataError) << c.name << ": " << r.err;
    for (const char* part : c.expected) EXPECT_TRUE(contains(r.err, part)) << c.name << ": \"" << part << "\" not in: " << r.err;
  }
}

TEST(ImportErrors, VispPoseFileThatIsNotAPoseVector) {
  const fs::path src = fixtures::fresh_dir("bad_visp");
  write(src / "pose_fPe_1.yaml", "rows: 5\ncols: 1\ndata:\n  - [0]\n  - [0]\n  - [0]\n  - [0]\n  - [0]\n");
  write(src / "pose_cPo_1.yaml", "rows: 6\ncols: 1\ndata:\n  - [0]\n  - [0]\n  - [0.5]\n  - [0]\n  - [0]\n  - [0]\n");
  const Outcome r = import_file(cli::SampleFormat::kVisp, src, fixtures::fresh_dir("bad_visp_out"));
  EXPECT_EQ(r.status, cli::kExitDataError);
  EXPECT_TRUE(contains(r.err, "pose_fPe_1.yaml")) << r.err;
  EXPECT_TRUE(contains(r.err, "vpPoseVector")) << r.err;
}

TEST(ImportErrors, UnreadableSourceAndBadArguments) {
  const fs::path dir = fixtures::fresh_dir("args_out");
  EXPECT_EQ(import_file(cli::SampleFormat::kOpenCv, dir / "missing.json", dir).status, cli::kExitNoInput);
  EXPECT_EQ(import_file(cli::SampleFormat::kVisp, dir / "no_such_dir", dir).status, cli::kExitNoInput);
  EXPECT_EQ(import_file(cli::SampleFormat::kOpenCv, dir / "x.json", dir, 1, 10).status, cli::kExitUsage);
  // A flag that cannot apply to the rotations written.
  const auto o = fixtures::realistic_options(Plan::kTiltedViews, 6, 3);
  const auto scene = core::make_synthetic_scene(o);
  Convention c;
  c.rotation = RotationForm::kRotationVector;
  const fs::path src = fixtures::fresh_dir("args_src");
  fixtures::write_opencv_json(src / "p.json", scene, c, 1280, 1024);
  cli::ImportArgs a;
  a.format = cli::SampleFormat::kOpenCv;
  a.source = src / "p.json";
  a.directory = dir;
  a.rows = a.cols = 10;
  a.pitch_m = 0.02;
  a.mask_type = "dot_grid";
  a.forced.rotation = RotationForm::kQuaternionXyzw;
  std::ostringstream out, err;
  EXPECT_EQ(cli::run_import(a, out, err), cli::kExitUsage);
  EXPECT_TRUE(contains(err.str(), "--quaternion-order")) << err.str();
  EXPECT_TRUE(fs::is_empty(dir));
}

namespace {

// A ViSP directory of rendered views (few, small): a session with copied images.
fs::path visp_source(const std::string& name, int views, std::uint64_t seed) {
  const auto o = fixtures::image_scene_options(views, seed);
  const auto scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir(name);
  fixtures::render_views(scene, o.image_width_px, o.image_height_px, src,
                         [](std::size_t k) { return "image-" + std::to_string(k + 1) + ".png"; });
  for (std::size_t k = 0; k < scene.problem.views.size(); ++k) {
    fixtures::write_visp_pose(src / ("pose_fPe_" + std::to_string(k + 1) + ".yaml"), scene.problem.views[k].base_T_flange);
  }
  return src;
}

Outcome import_visp(const fs::path& src, const fs::path& dir) {
  cli::ImportArgs a;
  a.format = cli::SampleFormat::kVisp;
  a.source = src;
  a.directory = dir;
  a.mask_type = "modified_circle_grid";
  a.rows = 7;
  a.cols = 9;
  a.pitch_m = 0.02;
  a.detector = cli::default_image_detector();
  std::ostringstream out, err;
  const int st = cli::run_import(a, out, err);
  return {st, out.str(), err.str()};
}

}  // namespace

// A previous import stays as it was when the next one is refused, and when the next one cannot
// write its session (session.json is in the way): no images directory, no temporary, left over.
TEST(ImportErrors, AFailedImportLeavesThePreviousSessionAndItsImages) {
  const fs::path src = visp_source("keep_src", 6, 41), dir = fixtures::fresh_dir("keep_out");
  const Outcome first = import_visp(src, dir);
  ASSERT_EQ(first.status, 0) << first.err;
  const std::string session = io::read_file(dir / "session.json");
  const std::set<std::string> before = listing(dir);
  ASSERT_EQ(std::count_if(before.begin(), before.end(), [](const std::string& e) { return e.rfind("images-", 0) == 0 && e.back() == '/'; }), 1);

  // Refused: a pose file of the next import is malformed.
  const fs::path bad = visp_source("keep_bad", 6, 42);
  write(bad / "pose_fPe_3.yaml", "rows: 6\ncols: 1\ndata: [1, 2, x]\n");
  const Outcome refused = import_visp(bad, dir);
  EXPECT_EQ(refused.status, cli::kExitDataError);
  EXPECT_TRUE(contains(refused.err, "pose_fPe_3.yaml")) << refused.err;
  EXPECT_EQ(io::read_file(dir / "session.json"), session);
  EXPECT_EQ(listing(dir), before);

  // Cannot be written: a directory stands where session.json would go in another DIR.
  const fs::path blocked = fixtures::fresh_dir("keep_blocked");
  fs::create_directories(blocked / "session.json" / "x");
  const std::set<std::string> blocked_before = listing(blocked);
  const Outcome failed = import_visp(src, blocked);
  EXPECT_EQ(failed.status, cli::kExitCantCreate) << failed.err;
  EXPECT_EQ(listing(blocked), blocked_before);
}

// Importing again into the same DIR replaces the images directory the old session used.
TEST(ImportErrors, ReimportReplacesTheImagesTheOldSessionUsed) {
  const fs::path src = visp_source("again_src", 5, 43), dir = fixtures::fresh_dir("again_out");
  ASSERT_EQ(import_visp(src, dir).status, 0);
  const io::Session one = io::load_session(dir);
  ASSERT_EQ(import_visp(src, dir).status, 0);
  const io::Session two = io::load_session(dir);
  const fs::path d1 = one.views.front().image->parent_path(), d2 = two.views.front().image->parent_path();
  EXPECT_NE(d1, d2);
  EXPECT_FALSE(fs::exists(d1));
  EXPECT_TRUE(fs::exists(*two.views.back().image));
  int image_dirs = 0;
  for (const auto& e : fs::directory_iterator(dir)) image_dirs += e.path().filename().string().rfind("images-", 0) == 0;
  EXPECT_EQ(image_dirs, 1);
}

namespace {

Outcome program(const std::string& args) {
  const std::string cmd = std::string(HANDEYECTL_PATH) + " " + args + " 2>&1";
  Outcome r{0, {}, {}};
  FILE* p = ::popen(cmd.c_str(), "r");
  std::array<char, 4096> buf{};
  while (p && std::fgets(buf.data(), buf.size(), p)) r.out += buf.data();
  const int st = p ? ::pclose(p) : -1;
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

}  // namespace

// The program's flags reach the import: the stated convention is taken, a wrong one is refused.
TEST(ImportErrors, TheProgramsFlagsFixTheConvention) {
  const auto o = fixtures::realistic_options(Plan::kTiltedViews, 10, 44);
  const auto scene = core::make_synthetic_scene(o);
  Convention c;
  c.rotation = RotationForm::kEuler;
  c.euler = core::kFixedXYZ;
  c.angle = AngleUnit::kDegrees;
  c.length = LengthUnit::kMillimetres;
  const fs::path src = fixtures::fresh_dir("prog_src");
  fixtures::write_opencv_yaml_records(src / "s.yaml", scene, c);
  const std::string common = " --mask dot_grid --rows 10 --cols 10 --pitch 0.02 --image-size-px 1280 1024";
  const Outcome ok = program("import opencv " + (src / "s.yaml").string() + " " + (src / "out").string() + common +
                         " --euler XYZ-fixed --angle-units deg --units mm --no-inverse-poses");
  EXPECT_EQ(ok.status, 0) << ok.out;
  EXPECT_TRUE(contains(ok.out, "Euler XYZ-fixed in degrees, mm, base_T_flange  [stated by the flags]")) << ok.out;
  EXPECT_TRUE(fs::exists(src / "out" / "session.json"));
  const Outcome wrong = program("import opencv " + (src / "s.yaml").string() + " " + (src / "out2").string() + common + " --units m");
  EXPECT_EQ(wrong.status, cli::kExitDataError) << wrong.out;
  EXPECT_TRUE(contains(wrong.out, "inconsistent")) << wrong.out;
  EXPECT_FALSE(fs::exists(src / "out2"));
  const Outcome usage = program("import nosuch " + (src / "s.yaml").string() + " " + (src / "out3").string() + common);
  EXPECT_EQ(usage.status, cli::kExitUsage) << usage.out;
}

// Whatever a file holds, the import answers with a status and a message, never a crash or an
// internal error: bytes of valid files of three layouts changed, cut and duplicated at random.
TEST(ImportErrors, MutatedFilesNeverCrashTheImport) {
  const auto o = fixtures::realistic_options(Plan::kTiltedViews, 4, 46);
  const auto scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("mut_src");
  Convention c;
  c.rotation = RotationForm::kQuaternionXyzw;
  fixtures::write_opencv_json(src / "a.json", scene, c, 1280, 1024);
  fixtures::write_opencv_yaml_records(src / "b.yaml", scene, c);
  fixtures::write_easy_handeye2(src / "c.samples", scene, "eye_in_hand");
  const std::vector<std::pair<cli::SampleFormat, fs::path>> files = {
      {cli::SampleFormat::kOpenCv, src / "a.json"}, {cli::SampleFormat::kOpenCv, src / "b.yaml"},
      {cli::SampleFormat::kEasyHandeye2, src / "c.samples"}};
  std::mt19937 rng(47);
  const std::string junk = "{}[]:,-.0123456789e\"' \n\t#&*!|>%@xyzw";
  int refused = 0, accepted = 0;
  for (const auto& [format, file] : files) {
    const std::string original = io::read_file(file);
    for (int trial = 0; trial < 60; ++trial) {
      std::string text = original;
      const int edits = 1 + static_cast<int>(rng() % 4);
      for (int e = 0; e < edits && !text.empty(); ++e) {
        const std::size_t at = rng() % text.size();
        switch (rng() % 4) {
          case 0: text[at] = junk[rng() % junk.size()]; break;
          case 1: text.erase(at, 1 + rng() % 40); break;
          case 2: text.insert(at, text.substr(rng() % text.size(), 1 + rng() % 60)); break;
          default: text.resize(at); break;
        }
      }
      const fs::path mutated = src / ("m" + file.extension().string());
      write(mutated, text);
      const Outcome r = import_file(format, mutated, fixtures::fresh_dir("mut_out"));
      ASSERT_TRUE(r.status == 0 || r.status == cli::kExitDataError) << "status " << r.status << ": " << r.err << "\n" << text;
      if (r.status == 0) ++accepted;
      else {
        ++refused;
        EXPECT_TRUE(contains(r.err, mutated.filename().string()) || contains(r.err, "convention") || contains(r.err, "camera pose"))
            << r.err;
      }
    }
  }
  std::cout << "mutated files: " << refused << " refused, " << accepted << " imported\n";
  EXPECT_GT(refused, 90);
}

// Nested YAML aliases would expand to 10^9 values: refused, not expanded.
TEST(ImportErrors, ExpandingYamlAliasesAreRefused) {
  const fs::path src = fixtures::fresh_dir("laughs");
  std::string y = "a0: &a0 [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n";
  for (int i = 1; i < 10; ++i) {
    y += "a" + std::to_string(i) + ": &a" + std::to_string(i) + " [";
    for (int j = 0; j < 10; ++j) y += std::string(j ? ", " : "") + "*a" + std::to_string(i - 1);
    y += "]\n";
  }
  write(src / "l.yaml", y);
  const Outcome r = import_file(cli::SampleFormat::kOpenCv, src / "l.yaml", fixtures::fresh_dir("laughs_out"));
  EXPECT_EQ(r.status, cli::kExitDataError);
  EXPECT_TRUE(contains(r.err, "aliases")) << r.err;
}
