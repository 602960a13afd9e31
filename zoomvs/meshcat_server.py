"""A meshcat server that listens on the loopback interface only.

meshcat's own ``meshcat-server`` binds its ZMQ socket to 127.0.0.1 but its web server to every
interface. This runs the same bridge with the web server bound to 127.0.0.1, prints one JSON line
``{"zmq_url": …, "web_url": …}`` on stdout, and serves until it is terminated.

    python -m zoomvs.meshcat_server
"""

from __future__ import annotations

import json
import sys

from meshcat.servers.zmqserver import ZMQWebSocketBridge

LOOPBACK = "127.0.0.1"


class LoopbackBridge(ZMQWebSocketBridge):
    """meshcat's ZMQ/websocket bridge with its HTTP server bound to 127.0.0.1."""

    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kwargs: listen(port, address=LOOPBACK, **kwargs)
        return app


def main() -> None:
    bridge = LoopbackBridge(host=LOOPBACK)
    print(json.dumps({"zmq_url": bridge.zmq_url, "web_url": bridge.web_url}), flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    sys.exit(0)


if __name__ == "__main__":
    main()
