"""The HTTP API: request and response schemas, dependencies, the problem
handlers and one router per resource (`routes`). The only room, with the app
factory (`server.app`), that imports FastAPI."""
