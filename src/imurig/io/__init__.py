"""One module per file format: read_* / write_* functions."""
