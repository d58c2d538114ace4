// The systemd service-manager notification protocol (sd_notify(3)), spoken
// directly: one datagram of "KEY=VALUE\n" lines to the AF_UNIX socket named
// by $NOTIFY_SOCKET. systemd documents this protocol as stable for other
// implementations, so the server needs no libsystemd. Outside systemd (no
// $NOTIFY_SOCKET: a shell, a test, a container) every call is a no-op.
//
//   SdNotify("READY=1");                       // Type=notify: started
//   absl::Duration every = SdWatchdogInterval();  // WatchdogSec=, halved
//   ... SdNotify("WATCHDOG=1") at least that often ...
//   SdNotify("STOPPING=1\nSTATUS=draining streams");
#ifndef MOANA_SERVER_SD_NOTIFY_H_
#define MOANA_SERVER_SD_NOTIFY_H_

#include <string>

#include "absl/status/status.h"
#include "absl/time/time.h"

namespace moana::server {

/// Sends `state` (newline-separated assignments, e.g. "READY=1") to the
/// service manager. Returns OK when sent or when there is no manager to tell
/// ($NOTIFY_SOCKET unset or empty); INVALID_ARGUMENT for a socket path that
/// is not absolute or abstract ('@') or too long; UNAVAILABLE when the socket
/// cannot be reached (the message names it). Thread-safe.
absl::Status SdNotify(const std::string& state);

/// How often to send "WATCHDOG=1": half of $WATCHDOG_USEC (systemd's
/// WatchdogSec=), as sd_watchdog_enabled(3) advises. Zero when the watchdog
/// is off: unset, unparsable, or $WATCHDOG_PID naming another process.
absl::Duration SdWatchdogInterval();

}  // namespace moana::server

#endif  // MOANA_SERVER_SD_NOTIFY_H_
