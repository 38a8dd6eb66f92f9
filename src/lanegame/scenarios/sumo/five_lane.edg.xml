<?xml version="1.0" encoding="UTF-8"?>
<!-- Each lane carries its terrain (0.5 paved, -1 unpaved) as a lane parameter; SUMO lane 0
     is the rightmost (grid lane 5). region_length: the grid region of 5 rows (150 m). -->
<edges>
    <edge id="approach" from="n0" to="n1" numLanes="5" speed="35">
        <lane index="0"><param key="terrain" value="-1"/></lane>
        <lane index="1"><param key="terrain" value="0.5"/></lane>
        <lane index="2"><param key="terrain" value="0.5"/></lane>
        <lane index="3"><param key="terrain" value="0.5"/></lane>
        <lane index="4"><param key="terrain" value="-1"/></lane>
        <param key="region_length" value="5"/>
    </edge>
    <edge id="bend" from="n1" to="n2" numLanes="5" speed="35">
        <lane index="0"><param key="terrain" value="-1"/></lane>
        <lane index="1"><param key="terrain" value="-1"/></lane>
        <lane index="2"><param key="terrain" value="0.5"/></lane>
        <lane index="3"><param key="terrain" value="0.5"/></lane>
        <lane index="4"><param key="terrain" value="0.5"/></lane>
        <param key="region_length" value="5"/>
    </edge>
    <edge id="works" from="n2" to="n3" numLanes="5" speed="35">
        <lane index="0"><param key="terrain" value="0.5"/></lane>
        <lane index="1"><param key="terrain" value="0.5"/></lane>
        <lane index="2"><param key="terrain" value="0.5"/></lane>
        <lane index="3"><param key="terrain" value="-1"/></lane>
        <lane index="4"><param key="terrain" value="-1"/></lane>
        <param key="region_length" value="5"/>
    </edge>
    <edge id="exit" from="n3" to="n4" numLanes="5" speed="35">
        <lane index="0"><param key="terrain" value="-1"/></lane>
        <lane index="1"><param key="terrain" value="0.5"/></lane>
        <lane index="2"><param key="terrain" value="0.5"/></lane>
        <lane index="3"><param key="terrain" value="0.5"/></lane>
        <lane index="4"><param key="terrain" value="-1"/></lane>
        <param key="region_length" value="5"/>
    </edge>
</edges>
