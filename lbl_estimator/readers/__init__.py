"""Readers of real outside files (glider files, CSV logs, tables, configuration text): ROS-free
and simulation-free, so field tools and the simulation use the same code. Each reader returns
values or raises the project's own error naming the file, the line or offset, and the
problem."""
