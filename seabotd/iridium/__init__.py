"""Iridium SBD link (AT codec, MO telemetry, MT missions): not built yet.

The layout reserves its place; HARDWARE.md describes the modem protocol it will speak.
"""
