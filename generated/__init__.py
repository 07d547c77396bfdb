"""What `make derive` wrote: C kernels, manifest.json, equations.md (package data of dualarm; the kernels are compiled into dualarm._kernels)."""
