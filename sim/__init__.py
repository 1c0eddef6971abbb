"""CanonNav simulator (MuJoCo): procedural worlds, cameras, expert demonstrations and the closed-loop benchmark."""
