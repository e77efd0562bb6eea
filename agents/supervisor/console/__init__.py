"""The supervisor console: a supervisor agent whose decisions come from a person in a
web browser (`reducer.py` the pure agent, `protocol.py` the page's messages, `view.py`
what the page shows, `server.py` the web server beside the node shell)."""
