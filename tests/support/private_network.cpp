// Linked into the test programs that serve or reach the simulated GigE camera (the camera owns UDP
// port 3956 of its address, so two such tests on one loopback would answer each other's packets):
// before main, the process moves into a network namespace of its own with its own loopback, which
// every process it starts (handeye-sim, handeyed, handeyectl) inherits. Tests of other processes,
// other ctest runs and other clones on the machine then never meet on 127.0.0.1, and ctest may run
// them in parallel.
//
// Needs root (CAP_SYS_ADMIN). Without it, or with HANDEYE_TEST_SHARED_NETWORK set, the process stays
// on the machine's loopback; tests/CMakeLists.txt then serialises these tests (RESOURCE_LOCK).
#include <fcntl.h>
#include <net/if.h>
#include <sched.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>

namespace {

bool bring_loopback_up() {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return false;
  ifreq ifr{};
  std::strncpy(ifr.ifr_name, "lo", IFNAMSIZ - 1);
  bool ok = ::ioctl(fd, SIOCGIFFLAGS, &ifr) == 0;
  ifr.ifr_flags = static_cast<short>(ifr.ifr_flags | IFF_UP | IFF_RUNNING);
  ok = ok && ::ioctl(fd, SIOCSIFFLAGS, &ifr) == 0;
  ::close(fd);
  return ok;
}

struct PrivateLoopback {
  PrivateLoopback() {
    if (std::getenv("HANDEYE_TEST_SHARED_NETWORK") != nullptr) return;
    const int previous = ::open("/proc/self/ns/net", O_RDONLY | O_CLOEXEC);
    if (previous < 0) return;
    if (::unshare(CLONE_NEWNET) == 0 && !bring_loopback_up()) {
      (void)::setns(previous, CLONE_NEWNET);  // a namespace without a loopback: back to the machine's
    }
    ::close(previous);
  }
};

const PrivateLoopback private_loopback;

}  // namespace
