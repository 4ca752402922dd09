"""seabotd: the onboard daemon of the SeaBot profiling float."""

__version__ = "0.1.0"
