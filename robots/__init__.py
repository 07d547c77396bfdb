"""The packaged robot files, package data of dualarm: `read_robot(name)` of
`dualarm.model.robot` reads `<name>.toml`."""
