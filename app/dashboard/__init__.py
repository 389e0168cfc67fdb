"""The operations dashboard: a live page at ``/dashboard`` and the reads only it needs."""
