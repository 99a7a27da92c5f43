// Binding the loopback servers of the tests and benches. cpp-httplib, as Debian builds it,
// listens with a backlog of 5: a burst of 32 new connections overflows it, and the kernel's
// dropped SYNs come back a second later, a stall a real server (uvicorn listens with 2048)
// never shows and the client would be charged for. So the socket is noted as it is made and
// listened on again, wider (Linux takes a second listen() as a new backlog).
#pragma once

#include <httplib.h>
#include <sys/socket.h>

#include <memory>
#include <string>

namespace covlm::testing {

// Binds to host:port (0: any free port); the port, or -1 when it cannot bind or listen.
inline int bind_loopback(httplib::Server& server, int port = 0, const std::string& host = "127.0.0.1",
                         int backlog = 1024) {
  auto fd = std::make_shared<socket_t>(INVALID_SOCKET);
  server.set_socket_options([fd](socket_t sock) {
    httplib::default_socket_options(sock);
    *fd = sock;
  });
  const int bound = port > 0 ? (server.bind_to_port(host, port) ? port : -1) : server.bind_to_any_port(host);
  if (bound <= 0 || *fd == INVALID_SOCKET || ::listen(*fd, backlog) != 0) return -1;
  return bound;
}

}  // namespace covlm::testing
