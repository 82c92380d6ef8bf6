"""Views: the decomposition strategies and exact area resizing."""
