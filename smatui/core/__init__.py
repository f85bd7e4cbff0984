"""The shared vocabulary of smatui: errors, phases, statuses, limits and other small types every layer uses."""
