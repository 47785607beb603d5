import struct,sys
b=bytearray(open(sys.argv[1],'rb').read())
i=8; n=0
while i+9<=len(b):
    op=b[i]; ln=struct.unpack_from('<Q',b,i+1)[0]
    if op==0x06:
        struct.pack_into('<I',b,i+9+24,0); n+=1
    if op==0x0F: break
    i+=9+ln
open(sys.argv[2],'wb').write(b); print(n,'chunks')
