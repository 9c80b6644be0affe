"""The ``flowportrait`` command line (thin: parse, build a config, call the library)."""
