<?xml version="1.0" encoding="UTF-8"?>
<!-- T-junction at the origin: an east-west main road and a side road from the south. -->
<nodes>
    <node id="centre" x="0.0" y="0.0" type="priority"/>
    <node id="south" x="0.0" y="-100.0" type="priority"/>
    <node id="east" x="100.0" y="0.0" type="priority"/>
    <node id="west" x="-100.0" y="0.0" type="priority"/>
</nodes>
