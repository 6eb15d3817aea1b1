"""uavsearch.transport: Zenoh sessions, key expressions, the codec boundary, the asyncio bridge and the fault shim."""
