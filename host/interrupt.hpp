// Owns: the process's interrupt flag — the one global of vgr (docs/architecture.md): SIGINT and SIGTERM
// handlers that only record the signal, and the checks long-running commands (vgr fit, vgr prep) make
// between their steps to stop cleanly. A second signal ends the process at once (the default action).
#pragma once

namespace vgr {

// Installs the handlers for SIGINT and SIGTERM (idempotent). Only commands that check the flag install
// them; every other command keeps the default action (end at once).
void install_interrupt_handlers();
// The first SIGINT / SIGTERM received since the handlers were installed, or 0.
int interrupt_signal();
// Throws Interrupted (host/errors.hpp) with `message` when a signal was received.
void throw_if_interrupted(const char* message);

}  // namespace vgr
