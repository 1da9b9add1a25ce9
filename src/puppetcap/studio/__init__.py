"""The studio (the top layer): pose the puppet at a webcam and animate a character, live.

``puppetcap studio`` serves a local web app (:mod:`puppetcap.studio.server`): the browser
sends camera frames over a WebSocket, the server tracks the puppet
(:mod:`puppetcap.studio.live`), retargets each pose onto the character and answers with
its bone rotations; takes are kept in the project folder (:mod:`puppetcap.studio.takes`),
searched in the motion database and the results played, rendered and exported
(:mod:`puppetcap.studio.state`). The HTTP and WebSocket API is in ``docs/studio.md``.
"""
