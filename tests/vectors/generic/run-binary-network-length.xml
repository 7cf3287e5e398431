<?xml version="1.0"?>
<!-- Reconstructed from flightgear-protocols.md section 2.2 (the [RUN] network-order vector). -->
<PropertyList>
 <generic>
  <output>
   <binary_mode>true</binary_mode>
   <binary_footer>length</binary_footer>
   <chunk><name>b</name><node>/test/byte</node><type>byte</type></chunk>
   <chunk><name>w</name><node>/test/word</node><type>word</type></chunk>
   <chunk><name>i</name><node>/test/int</node><type>int</type></chunk>
   <chunk><name>x</name><node>/test/fixed</node><type>fixed</type></chunk>
   <chunk><name>f</name><node>/test/float</node><type>float</type></chunk>
   <chunk><name>d</name><node>/test/double</node><type>double</type></chunk>
   <chunk><name>t</name><node>/test/bool</node><type>bool</type></chunk>
  </output>
 </generic>
</PropertyList>
