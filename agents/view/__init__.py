"""Seeing a mission: a Rerun recording of every mission (`OUT/mission.rrd`), a live view in the
browser (`uavsearch mission --view`) and replays (`uavsearch view`). Optional: `pip install
'uavsearch[view]'`; without it nothing else changes (`adapter.ViewUnavailable` says what to install).
"""
