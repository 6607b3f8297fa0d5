"""Driving a real Roomba over its serial Open Interface, and a virtual one to test with."""
