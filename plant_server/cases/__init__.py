"""Readers of grid case files (PSS/E raw and dyr, MATPOWER .m) into ``plant_server.case.Case``;
``plant_server.cases.registry`` picks the reader from the file name."""
