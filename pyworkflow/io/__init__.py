"""Files: the path file (HDF5) and provenance stamps."""
