"""The HTTP/WebSocket layer: routers, schemas, dependencies, the stream hub."""
