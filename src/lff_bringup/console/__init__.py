"""``lff-console``: the live console in the browser (issue 12), its own process beside the graph.

What it holds:

- ``protocol`` (ROS-free): the WebSocket protocol: binary batch frames, validation of every client
  message (:class:`~lff_bringup.console.protocol.ClientError`), parameter value checks against the
  nodes' descriptors, the bounded per-client queue (oldest batch dropped and counted);
- ``streams`` (ROS-free): live decoding of the serialized state topics into columns (the bag reader's
  vectorised CDR decoder), the per-node tick statistics seen from the stamps, the running RMSE(F_e - F_h)
  per trajectory phase, and the batcher that turns samples into ~30 Hz frames without dropping any;
- ``replay`` (ROS-free): ``--bag BAG`` played into the same batches (play, pause, seek, speed);
- ``ros_io``: the two ROS threads of the console process (raw subscriptions of the state topics on
  their own context and executor; parameters, e-stop/reset/start services through
  :class:`lff_bringup.params.client.ParamSession`);
- ``foxglove_bridge`` (ROS-free): ``--foxglove PORT``, the same data (the serialized samples, ros2msg schemas,
  CDR), parameters and e-stop/reset/start services over the Foxglove WebSocket protocol (foxglove-sdk), fed by
  the live source's sample and message hooks;
- ``server``: the aiohttp server (one page, its static files, uPlot from the npm package installed by
  ``make setup``, one WebSocket) and ``cli`` (``main()``);
- ``web/``: the page (HTML, JS, CSS) and its ``package.json`` / ``package-lock.json``.

What it may import: ``lff_bringup.params`` (the parameter client), ``lff_bringup.bag`` (reader, message
definitions), ``lff_bringup.bringup.graph`` (node and topic names), ``lff_common``, ROS and ``foxglove``
(foxglove-sdk). Nothing in the control path imports it: ``lff-bringup --console`` starts it as a subprocess.
"""
