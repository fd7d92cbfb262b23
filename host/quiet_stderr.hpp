// Owns: QuietStderr, a scope in which the process's stderr (file descriptor 2) goes to /dev/null, for the
// libraries that print their own complaints there (libpng, FFmpeg, OpenCV's logging, the OpenCL C
// compiler): vgr reports the problem itself, in one line. VGR_VERBOSE=1 keeps their output.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <fcntl.h>
#include <unistd.h>

namespace vgr {

class QuietStderr {
public:
    QuietStderr() {
        if (const char* v = std::getenv("VGR_VERBOSE"); v && *v && *v != '0') return;
        std::fflush(stderr);
        saved_ = ::dup(2);
        const int nul = ::open("/dev/null", O_WRONLY | O_CLOEXEC);
        if (saved_ >= 0 && nul >= 0) ::dup2(nul, 2);
        if (nul >= 0) ::close(nul);
    }
    ~QuietStderr() {
        if (saved_ < 0) return;
        std::fflush(stderr);
        ::dup2(saved_, 2);
        ::close(saved_);
    }
    QuietStderr(const QuietStderr&) = delete;
    QuietStderr& operator=(const QuietStderr&) = delete;

private:
    int saved_ = -1;
};

}  // namespace vgr
