"""Teleoperation console for laparoscopic telesurgery research.

A simulated (or hardware-linked) Berkeley/UCSF telesurgical workstation: the 6-DOF master, the slave's
parallel gross-positioning stage with its hydraulic millirobot wrist, the teleoperation controllers of
Cavusoglu (1997) chapter 5 under communication delay, the force-bounding safety layer of chapter 6, and
3D surface reconstruction from laparoscope images (chapter 7).
"""

__version__ = "0.1.0"
