// libFuzzer target: the result reader (handeye-result/1) and every export of what it read, on
// arbitrary bytes: a stored result.json the daemon and handeyectl report read back.
#include <cstddef>
#include <cstdint>
#include <string>

#include "handeye/io/export.hpp"
#include "handeye/io/session.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const handeye::io::StoredResult r = handeye::io::parse_result(text, "fuzz/result.json");
    (void)handeye::io::to_ros_yaml(r);
    (void)handeye::io::to_urdf(r);
    (void)handeye::io::to_opencv_yaml(r);
  } catch (const handeye::io::InputError&) {
  }
  return 0;
}
