"""Change streams: WebSockets that push assignments to shuttles and plan and posterior changes
to dashboards."""
