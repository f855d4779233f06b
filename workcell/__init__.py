"""The `workcell` command: the one place that sees both the twin (twin/) and
the server (server/). The twin never imports the server; the server imports
the twin; this package joins their subcommands."""
