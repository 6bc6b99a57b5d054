"""Bag tools by concern: reading (MCAP parsing, recovery), text, decoding to time series, control-effort
bounds, plotting; :mod:`harpy_bringup.bag_tools` is their public face."""
