"""Inputs: ISO 8608 roads, tracks, the quasi-steady lap simulator and CSV traces."""
from ._road import Road, iso8608_road, road_eval
