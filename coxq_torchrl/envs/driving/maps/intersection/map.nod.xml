<?xml version="1.0" encoding="UTF-8"?>
<!-- 4-way junction at the origin, arms of 100 m (coxq-torchrl driving scenario). -->
<nodes>
    <node id="centre" x="0.0" y="0.0" type="priority"/>
    <node id="south" x="0.0" y="-100.0" type="priority"/>
    <node id="north" x="0.0" y="100.0" type="priority"/>
    <node id="east" x="100.0" y="0.0" type="priority"/>
    <node id="west" x="-100.0" y="0.0" type="priority"/>
</nodes>
