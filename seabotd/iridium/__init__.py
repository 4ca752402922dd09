"""Iridium SBD link (docs/iridium.md).

`codec` turns the MO telemetry and the authenticated MT commands and missions into bytes
and back (pure: no I/O, no clock); `shore` is the shore's command line,
`seabotd iridium`. The package's other modules run the modem's sessions.
"""
