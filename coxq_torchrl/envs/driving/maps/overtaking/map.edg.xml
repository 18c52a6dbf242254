<?xml version="1.0" encoding="UTF-8"?>
<!-- Lane 0 is the right lane, lane 1 the overtaking lane. 13.89 m/s = 50 km/h. -->
<edges>
    <edge id="road" from="west" to="east" numLanes="2" speed="13.89" priority="1"/>
</edges>
