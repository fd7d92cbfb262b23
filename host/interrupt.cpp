// Owns: the implementation of interrupt.hpp. The flag is a volatile std::sig_atomic_t written only by the
// handler, which makes async-signal-safe calls only (signal, raise).
#include "host/interrupt.hpp"

#include <csignal>

#include "host/errors.hpp"

namespace vgr {
namespace {

// The one global (documented in docs/architecture.md): the first SIGINT / SIGTERM's number, 0 before.
volatile std::sig_atomic_t g_interrupt_signal = 0;

extern "C" void vgr_on_interrupt(int sig) {
    if (g_interrupt_signal != 0) {
        // The second signal: the default action now (the process ends, killed by the signal).
        std::signal(sig, SIG_DFL);
        std::raise(sig);
        return;
    }
    g_interrupt_signal = sig;
}

}  // namespace

void install_interrupt_handlers() {
    struct sigaction sa {};
    sa.sa_handler = vgr_on_interrupt;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART;  // blocking reads and writes go on; the flag is checked between steps
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
}

int interrupt_signal() { return g_interrupt_signal; }

void throw_if_interrupted(const char* message) {
    if (const int sig = g_interrupt_signal) throw Interrupted(message, sig);
}

}  // namespace vgr
