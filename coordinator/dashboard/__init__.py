"""``animat dashboard``: a live, read-only page of runs, experiments, workers and robot trials.

``state`` gathers what is known into plain objects (no network, no browser), ``follow`` feeds it
from zenoh and from directories, ``page`` draws it with Bokeh, ``serve`` runs the server.
"""
